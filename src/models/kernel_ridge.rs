//! STUB: to be written (see the issue for this model).

use super::{FoldInput, FoldOutput, ModelContext, ModelError, ParamError, PoseModel};
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct KernelRidgeParams {}

impl KernelRidgeParams {
    pub fn validate(&self) -> Result<(), ParamError> {
        Ok(())
    }
}

pub struct KernelRidge {
    pub params: KernelRidgeParams,
}

impl KernelRidge {
    pub fn new(params: KernelRidgeParams) -> Self {
        Self { params }
    }
}

impl PoseModel for KernelRidge {
    fn run_fold(&self, _fold: &FoldInput, _ctx: &ModelContext) -> Result<FoldOutput, ModelError> {
        Err(ModelError::Other("kernel_ridge is not implemented yet".into()))
    }
}
