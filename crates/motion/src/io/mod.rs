//! Motion file formats: NPY arrays, BVH import/export, ASF/AMC import, JSON export, and the import
//! report of a BVH file (`report`).

pub mod amc;
pub mod bvh;
pub mod bvh_export;
pub mod json;
pub mod npy;
pub mod report;
