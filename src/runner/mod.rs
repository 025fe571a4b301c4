//! The fold runner (issue 4): planning, hashing, cache, parallel execution, provenance.
//! STUB except `store`, which fixes the results format that the report reads.

pub mod store;
