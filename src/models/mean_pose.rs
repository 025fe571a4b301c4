//! STUB: to be written (see the issue for this model).

use super::{FoldInput, FoldOutput, ModelContext, ModelError, ParamError, PoseModel};
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct MeanPoseParams {}

impl MeanPoseParams {
    pub fn validate(&self) -> Result<(), ParamError> {
        Ok(())
    }
}

pub struct MeanPose {
    pub params: MeanPoseParams,
}

impl MeanPose {
    pub fn new(params: MeanPoseParams) -> Self {
        Self { params }
    }
}

impl PoseModel for MeanPose {
    fn run_fold(&self, _fold: &FoldInput, _ctx: &ModelContext) -> Result<FoldOutput, ModelError> {
        Err(ModelError::Other("mean_pose is not implemented yet".into()))
    }
}
