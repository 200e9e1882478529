//! Motion file formats: NPY arrays, BVH import/export, ASF/AMC import, JSON export, glTF 2.0
//! (binary .glb) export, and the import report of a BVH file (`report`).

pub mod amc;
pub mod bvh;
pub mod bvh_export;
pub mod bvh_rig;
pub mod gltf;
pub mod json;
pub mod npy;
pub mod report;
