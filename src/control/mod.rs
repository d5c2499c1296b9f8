//! The controller: computed torque with gain scheduling and a reaction time
//! (`../shared/spec/model.md`, "The controller"). It only sees angles, rates, time and the
//! vehicle acceleration it perceives; it returns generalised torques. The plant is elsewhere.

use crate::model::Chain;
use crate::modelfile::{Feedforward, Gains};
use crate::signal::Pulse;
use nalgebra::SVector;

pub mod combined;
pub mod muscles;

/// The controller side of the plant/controller interface.
pub trait Controller<const N: usize> {
    /// Generalised control torques `E` at time `t` for the measured state.
    fn torque(&self, t: f64, phi: &SVector<f64, N>, dphi: &SVector<f64, N>, pulse: &Pulse) -> SVector<f64, N>;
    /// Times at which the control law is not smooth in time (gain switch, kinks of a delayed
    /// input): an integrator must step exactly onto them.
    fn breakpoints(&self, pulse: &Pulse, t_start: f64, t_end: f64) -> Vec<f64>;
}

/// Per-segment gain vectors and timing of a computed-torque controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Schedule<const N: usize> {
    /// Proportional gains before `tp`, 1/s^2.
    pub kp_low: SVector<f64, N>,
    /// Derivative gains before `tp`, 1/s.
    pub kd_low: SVector<f64, N>,
    /// Proportional gains from `tp` on, 1/s^2.
    pub kp_high: SVector<f64, N>,
    /// Derivative gains from `tp` on, 1/s.
    pub kd_high: SVector<f64, N>,
    /// Perception time `tp = t0 + Tr`.
    pub tp_s: f64,
    /// Reaction time `Tr`, s.
    pub reaction_time_s: f64,
    /// How the maneuver is perceived after `tp`.
    pub feedforward: Feedforward,
}

impl<const N: usize> Schedule<N> {
    /// Build it from its parts (see the type).
    pub fn new(gains: &[Gains], onset_s: f64, reaction_time_s: f64, feedforward: Feedforward) -> Self {
        let f = |sel: fn(&Gains) -> f64| SVector::<f64, N>::from_fn(|i, _| sel(&gains[i]));
        Schedule {
            kp_low: f(|g| g.kp_low),
            kd_low: f(|g| g.kd_low),
            kp_high: f(|g| g.kp_high),
            kd_high: f(|g| g.kd_high),
            tp_s: onset_s + reaction_time_s,
            reaction_time_s,
            feedforward,
        }
    }
    /// `v = -Kd phi' - Kp (phi - phi_d)` with the gains in force at `t`.
    #[inline]
    pub fn demand(&self, t: f64, phi: &SVector<f64, N>, dphi: &SVector<f64, N>, phi_d: &SVector<f64, N>) -> SVector<f64, N> {
        let (kp, kd) = if t < self.tp_s { (&self.kp_low, &self.kd_low) } else { (&self.kp_high, &self.kd_high) };
        -kd.component_mul(dphi) - kp.component_mul(&(phi - phi_d))
    }
    /// The perceived disturbance `a^(t)`.
    #[inline]
    pub fn perceived_accel(&self, t: f64, pulse: &Pulse) -> f64 {
        if t < self.tp_s {
            return 0.0;
        }
        match self.feedforward {
            Feedforward::Perceived => pulse.at(t),
            Feedforward::Delayed => pulse.at(t - self.reaction_time_s),
            Feedforward::None => 0.0,
        }
    }
}

/// Computed-torque controller with an internal model of the chain.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ComputedTorque<const N: usize> {
    /// The controller's internal model.
    pub internal: Chain<N>,
    /// Gains, perception time and feedforward.
    pub schedule: Schedule<N>,
    /// Demand posture: the initial absolute angles (rad).
    pub phi_d: SVector<f64, N>,
}

impl<const N: usize> Controller<N> for ComputedTorque<N> {
    #[inline]
    fn torque(&self, t: f64, phi: &SVector<f64, N>, dphi: &SVector<f64, N>, pulse: &Pulse) -> SVector<f64, N> {
        let v = self.schedule.demand(t, phi, dphi, &self.phi_d);
        let a_hat = self.schedule.perceived_accel(t, pulse);
        self.internal.mass_matrix(phi) * v + self.internal.bias(phi, dphi) - self.internal.field(phi, a_hat)
    }

    fn breakpoints(&self, pulse: &Pulse, t_start: f64, t_end: f64) -> Vec<f64> {
        let mut b = vec![self.schedule.tp_s];
        if self.schedule.feedforward == Feedforward::Delayed {
            let tr = self.schedule.reaction_time_s;
            b.extend(pulse.time_s.iter().map(|t| t + tr).filter(|&t| t > self.schedule.tp_s));
        }
        b.retain(|&t| t > t_start && t < t_end);
        b
    }
}

/// No control at all: zero torques (a passive chain, for studies and tests).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Passive;

impl<const N: usize> Controller<N> for Passive {
    fn torque(&self, _t: f64, _phi: &SVector<f64, N>, _dphi: &SVector<f64, N>, _pulse: &Pulse) -> SVector<f64, N> {
        SVector::zeros()
    }
    fn breakpoints(&self, _pulse: &Pulse, _t_start: f64, _t_end: f64) -> Vec<f64> {
        Vec::new()
    }
}
