//! STUB: to be written (see the issue for this model).

use super::{FoldInput, FoldOutput, ModelContext, ModelError, ParamError, PoseModel};
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct KnnParams {}

impl KnnParams {
    pub fn validate(&self) -> Result<(), ParamError> {
        Ok(())
    }
}

pub struct Knn {
    pub params: KnnParams,
}

impl Knn {
    pub fn new(params: KnnParams) -> Self {
        Self { params }
    }
}

impl PoseModel for Knn {
    fn run_fold(&self, _fold: &FoldInput, _ctx: &ModelContext) -> Result<FoldOutput, ModelError> {
        Err(ModelError::Other("knn is not implemented yet".into()))
    }
}
