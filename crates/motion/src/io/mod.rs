//! Motion file formats: NPY arrays, BVH import/export, ASF/AMC import, JSON export.

pub mod amc;
pub mod bvh;
pub mod bvh_export;
pub mod json;
pub mod npy;
