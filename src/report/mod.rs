//! STUB: to be written.
pub mod pressure_map;
