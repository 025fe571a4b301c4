//! Motion patterns (docs/simulator.md "Motion patterns"): what the original participants did, at
//! `rate_hz` (7 Hz), each pattern for the right and then the left limb, with the frame counts
//! of the original study's files (docs/original-code.md §1.2). The limbs that do not move stay
//! nearly still with a small, smooth sway; the trunk sways and rolls a little.
//!
//! Motion ids are `2·pattern + side` (side 0 = right, 1 = left); their names are in
//! [`motion_names`]. Angles in radians, times in seconds.

use super::body::{neutral_pose, ArmPose, Dir, Elev, LegPose, Pose};
use super::params::{MotionParams, SimParams};
use crate::data::{Posture, Role, Subset};
use rand::Rng;
use std::f64::consts::{PI, TAU};

/// The patterns, in id order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Pattern {
    /// Supine, arm swept on the mat from the side toward overhead.
    ArmSweep,
    /// Supine, upper arm on the mat, the forearm swinging through vertical.
    ElbowFlex,
    /// Supine, upper arm near vertical in the air, the elbow flexing.
    ArmRaised,
    /// Supine, leg raised and abducted in the air (cross-validation participants).
    LegAir,
    /// Supine, leg abducted sliding on the mat (design participants).
    LegMat,
    /// Seated, arm reaching.
    SeatedReach,
    /// Seated, knee raised with the foot sliding toward the body.
    SeatedKnee,
    /// Uncertainty test set: leg in the air (subset 1).
    UncertaintyLegAir,
    /// Uncertainty test set: leg on the mat (subset 2).
    UncertaintyLegMat,
}

pub const PATTERNS: [Pattern; 9] = [
    Pattern::ArmSweep,
    Pattern::ElbowFlex,
    Pattern::ArmRaised,
    Pattern::LegAir,
    Pattern::LegMat,
    Pattern::SeatedReach,
    Pattern::SeatedKnee,
    Pattern::UncertaintyLegAir,
    Pattern::UncertaintyLegMat,
];

impl Pattern {
    pub fn name(self) -> &'static str {
        match self {
            Pattern::ArmSweep => "supine_arm_sweep",
            Pattern::ElbowFlex => "supine_elbow_flex",
            Pattern::ArmRaised => "supine_arm_raised",
            Pattern::LegAir => "supine_leg_air",
            Pattern::LegMat => "supine_leg_mat",
            Pattern::SeatedReach => "seated_arm_reach",
            Pattern::SeatedKnee => "seated_knee_raise",
            Pattern::UncertaintyLegAir => "uncertainty_leg_air",
            Pattern::UncertaintyLegMat => "uncertainty_leg_mat",
        }
    }
    pub fn index(self) -> usize {
        PATTERNS.iter().position(|p| *p == self).unwrap_or(0)
    }
    pub fn posture(self) -> Posture {
        match self {
            Pattern::SeatedReach | Pattern::SeatedKnee => Posture::Seated,
            _ => Posture::Supine,
        }
    }
    pub fn subset(self) -> Subset {
        match self {
            Pattern::UncertaintyLegAir => Subset::LegAir,
            Pattern::UncertaintyLegMat => Subset::LegMat,
            _ => Subset::Main,
        }
    }
    pub fn motion_id(self, side: usize) -> u8 {
        (2 * self.index() + side) as u8
    }
}

/// `(id, name)` of every motion.
pub fn motion_names() -> Vec<(u8, String)> {
    let mut v = Vec::new();
    for p in PATTERNS {
        for (side, s) in ["right", "left"].iter().enumerate() {
            v.push((p.motion_id(side), format!("{}_{s}", p.name())));
        }
    }
    v
}

/// One run of a pattern in a participant's recording.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Run {
    pub pattern: Pattern,
    pub side: usize,
    pub frames: usize,
}

/// The runs of one participant, in recording order.
pub fn script(role: Role, m: &MotionParams) -> Vec<Run> {
    let leg = match role {
        Role::Cv => (Pattern::LegAir, m.leg_air_frames),
        Role::Design => (Pattern::LegMat, m.leg_mat_frames),
    };
    let mut plan = vec![
        (Pattern::ArmSweep, m.arm_sweep_frames),
        (Pattern::ElbowFlex, m.elbow_flex_frames),
        (Pattern::ArmRaised, m.arm_raised_frames),
        leg,
        (Pattern::SeatedReach, m.seated_reach_frames),
        (Pattern::SeatedKnee, m.seated_knee_frames),
    ];
    if role == Role::Cv {
        plan.push((Pattern::UncertaintyLegAir, m.uncertainty_frames_per_side));
        plan.push((Pattern::UncertaintyLegMat, m.uncertainty_frames_per_side));
    }
    let mut runs = Vec::new();
    for (pattern, frames) in plan {
        for side in 0..2 {
            if frames > 0 {
                runs.push(Run {
                    pattern,
                    side,
                    frames,
                });
            }
        }
    }
    runs
}

/// A participant's habits: rest posture and how far each motion goes (drawn once).
#[derive(Clone, Debug, PartialEq)]
pub struct Habits {
    pub arm_rest_az: f64,
    pub leg_rest_az: f64,
    pub sweep_max_az: f64,
    pub elbow_max: f64,
    pub leg_air_max_el: f64,
    pub leg_abd_max: f64,
    pub knee_max_el: f64,
    pub ankle_rest: f64,
    pub wrist_rest: f64,
    pub tempo: f64,
    /// Share of each cycle held at the two ends of the range (0 = never still).
    pub pause: f64,
}

impl Habits {
    /// The habits from `rng` (one draw per range, in a fixed order) and the pause share from
    /// `pause_u`, a uniform number in [0, 1) drawn elsewhere (so that the first version's
    /// motion streams are unchanged).
    pub fn draw(p: &SimParams, rng: &mut impl Rng, pause_u: f64) -> Habits {
        let h = &p.motion.habits;
        let mut u = |r: [f64; 2]| rng.gen_range(r[0]..r[1]);
        Habits {
            arm_rest_az: u(h.arm_rest_az_rad),
            leg_rest_az: u(h.leg_rest_az_rad),
            sweep_max_az: u(h.sweep_max_az_rad),
            elbow_max: u(h.elbow_max_rad),
            leg_air_max_el: u(h.leg_air_max_el_rad),
            leg_abd_max: u(h.leg_abd_max_rad),
            knee_max_el: u(h.knee_max_el_rad),
            ankle_rest: p.body.ankle_plantarflex_deg.to_radians() + u(h.ankle_rest_jitter_rad),
            wrist_rest: p.body.wrist_flex_deg.to_radians(),
            tempo: u(h.tempo),
            pause: p.motion.pause_max * pause_u,
        }
    }
}

/// Smooth small sway: a sum of two sinusoids per degree of freedom, with random phases.
struct Sway {
    freq: [[f64; 2]; 12],
    phase: [[f64; 2]; 12],
}
impl Sway {
    fn draw(rng: &mut impl Rng) -> Sway {
        let mut s = Sway {
            freq: [[0.0; 2]; 12],
            phase: [[0.0; 2]; 12],
        };
        for k in 0..12 {
            for j in 0..2 {
                s.freq[k][j] = rng.gen_range(0.05..0.35);
                s.phase[k][j] = rng.gen_range(0.0..TAU);
            }
        }
        s
    }
    /// Value in about [−1, 1] of degree of freedom `k` at time `t`.
    fn at(&self, k: usize, t: f64) -> f64 {
        0.6 * (TAU * self.freq[k][0] * t + self.phase[k][0]).sin()
            + 0.4 * (TAU * self.freq[k][1] * t + self.phase[k][1]).sin()
    }
}

/// The poses of one run.
pub fn run_poses(
    run: &Run,
    p: &SimParams,
    habits: &Habits,
    base: &Pose,
    rng: &mut impl Rng,
) -> Vec<Pose> {
    let m = &p.motion;
    let sway = Sway::draw(rng);
    let sway_a = m.sway_deg.to_radians();
    let roll_sd = p.body.spine_roll_sd_deg.to_radians();
    let wrist_sd = p.body.wrist_sd_deg.to_radians();
    let ankle_sd = p.body.ankle_sd_deg.to_radians();
    let cycle = m.cycle_s * habits.tempo;
    let phase0: [f64; 3] = [
        rng.gen_range(0.0..0.3),
        rng.gen_range(0.0..TAU),
        rng.gen_range(0.0..TAU),
    ];
    let beta = match run.pattern.posture() {
        Posture::Supine => p.bed.supine_angle_deg,
        Posture::Seated => p.bed.seated_angle_deg,
    };
    let mut out = Vec::with_capacity(run.frames);
    for i in 0..run.frames {
        let t = i as f64 / m.rate_hz;
        // Progress through the motion's range, 0 → 1 → 0 once per cycle, held at both ends for
        // the participant's pause share (exactly the cosine when the share is 0).
        let hold = habits.pause;
        let prog = |k: usize, speed: f64| {
            let c = 0.5
                - 0.5
                    * (TAU * speed * t / cycle
                        + TAU * phase0[0]
                        + if k == 0 { 0.0 } else { phase0[k] })
                    .cos();
            ((c - 0.5 * hold) / (1.0 - hold)).clamp(0.0, 1.0)
        };
        let mut pose = *base;
        pose.bed_angle_deg = beta;
        // Sway of everything (the moving limb's sway is overwritten below).
        for s in 0..2 {
            let a = &mut pose.arms[s];
            a.upper.az += sway_a * sway.at(s, t);
            a.fore.az += sway_a * sway.at(2 + s, t);
            a.wrist_flex = habits.wrist_rest + wrist_sd * sway.at(4 + s, t);
            let l = &mut pose.legs[s];
            l.thigh.az += 0.5 * sway_a * sway.at(6 + s, t);
            l.shank.az += 0.5 * sway_a * sway.at(6 + s, t);
            l.ankle_flex = habits.ankle_rest + ankle_sd * sway.at(8 + s, t);
        }
        pose.thorax_roll = roll_sd * sway.at(10, t);
        pose.pelvis_roll = -0.5 * roll_sd * sway.at(10, t) + 0.5 * roll_sd * sway.at(11, t);
        pose.head_yaw = 2.0 * sway_a * sway.at(11, t);
        pose.head_nod = 0.5 * sway_a * sway.at(9, t);
        pose.dx_m += p.motion.sway_m * sway.at(0, 1.3 * t);
        pose.dy_m += p.motion.sway_m * sway.at(1, 1.3 * t);
        move_limb(run, habits, &sway, t, prog, rng, &mut pose);
        out.push(pose);
    }
    out
}

/// The moving limb of `run` (its pattern, its side) at time `t` s: `prog(k, speed)` is the
/// progress through the motion's range of its `k`th component, at `speed` times the cycle's
/// rate.
/// The uncertainty sets' frames are drawn from `rng`, one pose at a time.
fn move_limb(
    run: &Run,
    habits: &Habits,
    sway: &Sway,
    t: f64,
    prog: impl Fn(usize, f64) -> f64,
    rng: &mut impl Rng,
    pose: &mut Pose,
) {
    let side = run.side;
    match run.pattern {
        Pattern::ArmSweep => {
            let u = prog(0, 1.0);
            let az = habits.arm_rest_az + u * (habits.sweep_max_az - habits.arm_rest_az);
            let bend = 0.05 + 0.2 * prog(1, 0.7);
            pose.arms[side] = ArmPose {
                upper: Dir { az, el: Elev::Rest },
                fore: Dir {
                    az: az - bend,
                    el: Elev::Rest,
                },
                wrist_flex: pose.arms[side].wrist_flex,
            };
        }
        Pattern::ElbowFlex => {
            let u = prog(0, 1.3);
            let az = habits.arm_rest_az + 0.05 * sway.at(0, t);
            pose.arms[side] = ArmPose {
                upper: Dir { az, el: Elev::Rest },
                fore: Dir {
                    az: az + 0.1 * sway.at(1, t),
                    el: Elev::Rad(0.08 + u * habits.elbow_max),
                },
                wrist_flex: pose.arms[side].wrist_flex,
            };
        }
        Pattern::ArmRaised => {
            let u = prog(0, 1.3);
            let up_el = 1.32 + 0.18 * sway.at(2, t) + 0.08;
            let flex = 0.15 + u * (habits.elbow_max - 0.3);
            pose.arms[side] = ArmPose {
                upper: Dir {
                    az: 0.25 + 0.15 * sway.at(3, t),
                    el: Elev::Rad(up_el),
                },
                fore: Dir {
                    az: PI - 0.2 * sway.at(4, t),
                    el: Elev::Rad(up_el - flex),
                },
                wrist_flex: pose.arms[side].wrist_flex,
            };
        }
        Pattern::LegAir => {
            let el = 0.2 + prog(0, 1.0) * (habits.leg_air_max_el - 0.2);
            let az = habits.leg_rest_az + prog(1, 0.8) * habits.leg_abd_max * 0.7;
            let knee = 0.05 + 0.3 * prog(2, 1.4);
            pose.legs[side] = LegPose {
                thigh: Dir {
                    az,
                    el: Elev::Rad(el),
                },
                shank: Dir {
                    az,
                    el: Elev::Rad(el - knee),
                },
                ankle_flex: pose.legs[side].ankle_flex,
            };
        }
        Pattern::LegMat => {
            let az = habits.leg_rest_az + prog(0, 1.0) * habits.leg_abd_max;
            pose.legs[side] = LegPose {
                thigh: Dir { az, el: Elev::Rest },
                shank: Dir {
                    az: az - 0.03,
                    el: Elev::Rest,
                },
                ankle_flex: pose.legs[side].ankle_flex,
            };
        }
        Pattern::SeatedReach => {
            let az = 0.2 + 1.1 * prog(1, 0.9);
            let el = 0.35 + 1.0 * prog(0, 1.0);
            let bend = 0.1 + 0.5 * prog(2, 1.3);
            pose.arms[side] = ArmPose {
                upper: Dir {
                    az,
                    el: Elev::Rad(el),
                },
                fore: Dir {
                    az: az - 0.2 * bend,
                    el: Elev::Rad(el - bend),
                },
                wrist_flex: pose.arms[side].wrist_flex,
            };
        }
        Pattern::SeatedKnee => {
            let el = 0.03 + prog(0, 1.0) * habits.knee_max_el;
            let az = habits.leg_rest_az + 0.05 * sway.at(3, t);
            pose.legs[side] = LegPose {
                thigh: Dir {
                    az,
                    el: Elev::Rad(el),
                },
                shank: Dir { az, el: Elev::Rest },
                ankle_flex: pose.legs[side].ankle_flex,
            };
        }
        Pattern::UncertaintyLegAir => {
            // Hand-picked frames: clearly in the air, drawn independently.
            let el = rng.gen_range(0.3..habits.leg_air_max_el.max(0.35));
            let az = habits.leg_rest_az + rng.gen_range(0.0..0.45);
            let knee = rng.gen_range(0.0..0.3);
            pose.legs[side] = LegPose {
                thigh: Dir {
                    az,
                    el: Elev::Rad(el),
                },
                shank: Dir {
                    az,
                    el: Elev::Rad(el - knee),
                },
                ankle_flex: pose.legs[side].ankle_flex,
            };
        }
        Pattern::UncertaintyLegMat => {
            let az = habits.leg_rest_az + rng.gen_range(0.05..habits.leg_abd_max);
            pose.legs[side] = LegPose {
                thigh: Dir { az, el: Elev::Rest },
                shank: Dir {
                    az: az - 0.03,
                    el: Elev::Rest,
                },
                ankle_flex: pose.legs[side].ankle_flex,
            };
        }
    }
}

/// The rest pose of a participant with these habits.
pub fn base_pose(habits: &Habits) -> Pose {
    let mut p = neutral_pose(0.0);
    for s in 0..2 {
        p.arms[s].upper.az = habits.arm_rest_az;
        p.arms[s].fore.az = habits.arm_rest_az - 0.05;
        p.arms[s].wrist_flex = habits.wrist_rest;
        p.legs[s].thigh.az = habits.leg_rest_az;
        p.legs[s].shank.az = habits.leg_rest_az - 0.02;
        p.legs[s].ankle_flex = habits.ankle_rest;
    }
    p
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_frame_counts() {
        let m = MotionParams::default();
        let count = |role, sub: Subset| -> usize {
            script(role, &m)
                .iter()
                .filter(|r| r.pattern.subset() == sub)
                .map(|r| r.frames)
                .sum()
        };
        assert_eq!(count(Role::Cv, Subset::Main), 1720);
        assert_eq!(count(Role::Design, Subset::Main), 1670);
        assert_eq!(count(Role::Cv, Subset::LegAir), 50);
        assert_eq!(count(Role::Cv, Subset::LegMat), 50);
        assert_eq!(count(Role::Design, Subset::LegAir), 0);
        let supine: usize = script(Role::Cv, &m)
            .iter()
            .filter(|r| {
                r.pattern.posture() == Posture::Supine && r.pattern.subset() == Subset::Main
            })
            .map(|r| r.frames)
            .sum();
        assert_eq!(supine, 1130);
        let names = motion_names();
        assert_eq!(names.len(), 18);
        assert_eq!(names[0], (0, "supine_arm_sweep_right".to_string()));
    }
}
