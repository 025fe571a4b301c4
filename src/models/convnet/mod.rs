//! STUB: the Direct and Kinematic ConvNets (issue 6).

pub mod bench;

use super::{FoldInput, FoldOutput, ModelContext, ModelError, ParamError, PoseModel};
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct DirectParams {}
impl DirectParams {
    pub fn validate(&self) -> Result<(), ParamError> {
        Ok(())
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct KinematicParams {}
impl KinematicParams {
    pub fn validate(&self) -> Result<(), ParamError> {
        Ok(())
    }
}

pub struct DirectNet {
    pub params: DirectParams,
}
impl DirectNet {
    pub fn new(params: DirectParams) -> Self {
        Self { params }
    }
}
impl PoseModel for DirectNet {
    fn run_fold(&self, _fold: &FoldInput, _ctx: &ModelContext) -> Result<FoldOutput, ModelError> {
        Err(ModelError::Other("direct is not implemented yet".into()))
    }
}

pub struct KinematicNet {
    pub params: KinematicParams,
}
impl KinematicNet {
    pub fn new(params: KinematicParams) -> Self {
        Self { params }
    }
}
impl PoseModel for KinematicNet {
    fn run_fold(&self, _fold: &FoldInput, _ctx: &ModelContext) -> Result<FoldOutput, ModelError> {
        Err(ModelError::Other("kinematic is not implemented yet".into()))
    }
}
