//! STUB: to be written (see the issue for this model).

use super::{FoldInput, FoldOutput, ModelContext, ModelError, ParamError, PoseModel};
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct RidgeParams {}

impl RidgeParams {
    pub fn validate(&self) -> Result<(), ParamError> {
        Ok(())
    }
}

pub struct Ridge {
    pub params: RidgeParams,
}

impl Ridge {
    pub fn new(params: RidgeParams) -> Self {
        Self { params }
    }
}

impl PoseModel for Ridge {
    fn run_fold(&self, _fold: &FoldInput, _ctx: &ModelContext) -> Result<FoldOutput, ModelError> {
        Err(ModelError::Other("ridge is not implemented yet".into()))
    }
}
