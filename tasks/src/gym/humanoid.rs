//! `Humanoid-v3`: walk forward (by the centre of mass) while the torso stays
//! between 1 and 2 m high.

use super::numpy::{numpy_sum, numpy_sum_squares};
use super::{Definition, ResetNoise, StepOutcome};
use mujoco::{Data, Model};
use taskspec::{ContactForces, TaskConfig};

pub(crate) struct Humanoid;

impl Definition for Humanoid {
    fn model_file(&self) -> &'static str {
        "humanoid.xml"
    }

    fn frame_skip(&self) -> u32 {
        5
    }

    fn obs_dim(&self, model: &Model) -> usize {
        model.nq() - 2 + model.nv() + model.nbody() * (10 + 6 + 6) + model.nv()
    }

    fn reset_noise(&self) -> ResetNoise {
        ResetNoise::Uniform(1e-2)
    }

    fn x_position(&self, data: &Data) -> f64 {
        mass_center_x(data)
    }

    fn after_step(&self, data: &mut Data, config: TaskConfig) {
        if config.contact_forces == ContactForces::Computed {
            data.rne_post_constraint();
        }
    }

    fn observe(&self, data: &Data, config: TaskConfig, obs: &mut [f64]) {
        let parts = [&data.qpos()[2..], data.qvel(), data.cinert(), data.cvel(), data.qfrc_actuator(), data.cfrc_ext()];
        let mut at = 0;
        for part in parts {
            obs[at..at + part.len()].copy_from_slice(part);
            at += part.len();
        }
        let contact = at - data.cfrc_ext().len();
        if config.contact_forces == ContactForces::GymV3Zero {
            obs[contact..].fill(0.0);
        }
    }

    fn reward(&self, step: &StepOutcome<'_>) -> (f64, bool) {
        let data = step.data;
        let rewards = 1.25 * step.x_velocity + 5.0;
        let ctrl_cost = 0.1 * numpy_sum_squares(data.ctrl());
        let contact_cost = if step.config.contact_forces == ContactForces::Computed {
            (5e-7 * numpy_sum_squares(data.cfrc_ext())).min(10.0)
        } else {
            0.0
        };
        let z = data.qpos()[2];
        (rewards - (ctrl_cost + contact_cost), !(1.0 < z && z < 2.0))
    }
}

/// x of the centre of mass: sum(body_mass * xipos) / sum(body_mass).
fn mass_center_x(data: &Data) -> f64 {
    let mass = data.model().body_mass();
    let xipos = data.xipos();
    let weighted: f64 = mass.iter().zip(xipos.chunks_exact(3)).map(|(m, p)| m * p[0]).sum();
    weighted / numpy_sum(mass)
}
