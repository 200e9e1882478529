//! Motion file formats: NPY arrays, BVH import/export, ASF/AMC import, JSON export, glTF 2.0
//! (binary .glb) export.

pub mod amc;
pub mod bvh;
pub mod bvh_export;
pub mod gltf;
pub mod json;
pub mod npy;
