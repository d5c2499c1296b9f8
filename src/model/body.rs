//! The plant beyond the chain (`../shared/spec/extensions.md`): passive joints, plane contacts
//! with the seat and its supports, and a shoulder belt, each as a generalised force
//! `Q_j = F . dP/dphi_j` added to the chain's right-hand side. The controller is elsewhere: the
//! plant takes angles, rates, time and the generalised joint torques, and returns accelerations.
//!
//! Contacts and the belt switch: element `i` pushes (or pulls) only while its switching function
//! `s_i = min(delta, k delta + c delta')` (belt: `min(eps, k eps + c L')`) is positive. The
//! integrator keeps each element in a fixed *mode* (on or off) over a step, so that the
//! right-hand side is smooth within it, and locates the crossings of `s_i` (see `sim_ext`).

use crate::model::{solve_spd, Chain};
use crate::modelfile::blocks::retraction;
use crate::modelfile::ModelFile;
use nalgebra::SVector;

pub use crate::modelfile::blocks::MAX_ELEMENTS;

/// A passive joint with its segment index (`k` = the segment above the joint).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spring {
    /// Segment above the joint, 0-based.
    pub seg: usize,
    /// Linear stiffness, N m/rad.
    pub k: f64,
    /// Cubic stiffness, N m/rad^3.
    pub k3: f64,
    /// Damping, N m s/rad.
    pub c: f64,
}

/// A point fixed on a segment: `P = p_(s-1) + d u(phi_s) + e n(phi_s)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyPoint {
    /// Segment index, 0-based.
    pub seg: usize,
    /// Along the axis from the lower joint, m.
    pub d: f64,
    /// Forward of the axis, m.
    pub e: f64,
}

/// A plane wall with its contact point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wall {
    /// The contact point.
    pub point: BodyPoint,
    /// Unit vector from the body into the wall, (h, z).
    pub nu: [f64; 2],
    /// `nu . P0 + gap`: the penetration is `nu . P - reach`.
    pub reach_m: f64,
    /// Stiffness, N/m.
    pub k: f64,
    /// Damping, N s/m.
    pub c: f64,
}

/// The shoulder belt.
#[derive(Debug, Clone, PartialEq)]
pub struct BeltLine {
    /// The belt point on the body.
    pub point: BodyPoint,
    /// Anchor (h, z), m.
    pub anchor: [f64; 2],
    /// Stiffness, N/m.
    pub k: f64,
    /// Damping on `L'`, N s/m.
    pub c: f64,
    /// `L0 + slack`: the stretch is `L - rest_m + r(t)`.
    pub rest_m: f64,
    /// Retraction table (time s, m).
    pub table: Vec<Vec<f64>>,
}

/// The plant: the chain plus passive joints, contacts and a belt.
#[derive(Debug, Clone, PartialEq)]
pub struct Body<const N: usize> {
    /// The rigid chain.
    pub chain: Chain<N>,
    /// Joint-to-joint lengths, m.
    pub lengths: [f64; N],
    /// Initial absolute angles, rad.
    pub phi0: SVector<f64, N>,
    /// Passive joints.
    pub springs: Vec<Spring>,
    /// Contacts (element indices 0..walls.len()).
    pub walls: Vec<Wall>,
    /// The belt (element index walls.len()).
    pub belt: Option<BeltLine>,
}

/// Sines and cosines of the absolute angles.
#[derive(Debug, Clone, Copy)]
pub struct Trig<const N: usize> {
    /// `sin phi_j`.
    pub s: SVector<f64, N>,
    /// `cos phi_j`.
    pub c: SVector<f64, N>,
}

impl<const N: usize> Trig<N> {
    /// Exact sines and cosines.
    #[inline]
    pub fn of(phi: &SVector<f64, N>) -> Self {
        let mut s = SVector::<f64, N>::zeros();
        let mut c = SVector::<f64, N>::zeros();
        for j in 0..N {
            let (a, b) = phi[j].sin_cos();
            s[j] = a;
            c[j] = b;
        }
        Trig { s, c }
    }
}

/// Sines and cosines of slowly changing angles: an exact `sin_cos` at a reference angle, and
/// the angle-addition formulas with Taylor series of the offset (|d| <= 0.05 rad, truncation
/// below 1e-19) in between, so that most right-hand-side evaluations need no libm call.
#[derive(Debug, Clone, Copy)]
pub struct TrigCache<const N: usize> {
    phi: [f64; N],
    s: [f64; N],
    c: [f64; N],
}

impl<const N: usize> Default for TrigCache<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> TrigCache<N> {
    /// An empty cache.
    pub fn new() -> Self {
        TrigCache { phi: [f64::NAN; N], s: [0.0; N], c: [1.0; N] }
    }
    /// Sines and cosines of `phi`: from the cached angle by the angle-addition series where
    /// `|phi - cached| <= 0.05` (error below 1e-17), else by libm (and cached). A refreshed entry
    /// goes through the series with a zero difference, which returns it exactly, so that the
    /// series runs branch-free over every entry.
    #[inline(always)]
    pub fn get(&mut self, phi: &SVector<f64, N>) -> Trig<N> {
        let mut d = [0.0f64; N];
        let mut near = true;
        for j in 0..N {
            d[j] = phi[j] - self.phi[j];
            near &= d[j].abs() <= 0.05;
        }
        if !near {
            for j in 0..N {
                // A NaN difference (the empty cache) is refreshed too.
                if d[j].abs() > 0.05 || d[j].is_nan() {
                    let (a, b) = phi[j].sin_cos();
                    self.phi[j] = phi[j];
                    self.s[j] = a;
                    self.c[j] = b;
                    d[j] = 0.0;
                }
            }
        }
        let mut sn = SVector::<f64, N>::zeros();
        let mut cs = SVector::<f64, N>::zeros();
        for j in 0..N {
            let d = d[j];
            let d2 = d * d;
            // Horner forms of the series with reciprocal constants (no division).
            let cd = 1.0 - d2 * (1.0 / 2.0) * (1.0 - d2 * (1.0 / 12.0) * (1.0 - d2 * (1.0 / 30.0) * (1.0 - d2 * (1.0 / 56.0))));
            let sd = d * (1.0 - d2 * (1.0 / 6.0) * (1.0 - d2 * (1.0 / 20.0) * (1.0 - d2 * (1.0 / 42.0) * (1.0 - d2 * (1.0 / 72.0)))));
            sn[j] = self.s[j] * cd + self.c[j] * sd;
            cs[j] = self.c[j] * cd - self.s[j] * sd;
        }
        Trig { s: sn, c: cs }
    }
}

/// Position, Jacobian and velocity of a body point.
struct PointKin<const N: usize> {
    p: [f64; 2],
    jac: [[f64; 2]; N],
    v: [f64; 2],
}

impl<const N: usize> Body<N> {
    /// The plant of a (validated) model file.
    pub fn new(m: &ModelFile) -> Self {
        let chain = Chain::<N>::from_segments(&m.segments, m.gravity_mps2);
        let lengths = std::array::from_fn(|k| m.segments[k].length_m);
        let phi0 = SVector::<f64, N>::from_fn(|k, _| m.segments[k].initial_angle_deg.to_radians());
        let names: Vec<&str> = m.segments.iter().map(|s| s.name.as_str()).collect();
        let springs = m
            .passive
            .iter()
            .flatten()
            .map(|p| Spring { seg: p.joint.resolve(&names).expect("validated"), k: p.stiffness_nm_per_rad, k3: p.cubic_nm_per_rad3, c: p.damping_nms_per_rad })
            .collect();
        let mut body = Body { chain, lengths, phi0, springs, walls: Vec::new(), belt: None };
        let t0 = Trig::of(&phi0);
        let zero = SVector::<f64, N>::zeros();
        body.walls = m
            .contacts
            .iter()
            .flatten()
            .map(|c| {
                let point = BodyPoint { seg: c.segment.resolve(&names).expect("validated"), d: c.at_m, e: c.offset_m };
                let (sn, cs) = c.toward_deg.to_radians().sin_cos();
                let p0 = body.kin(&point, &t0, &zero).p;
                Wall { point, nu: [cs, sn], reach_m: cs * p0[0] + sn * p0[1] + c.gap_m, k: c.stiffness_n_per_m, c: c.damping_ns_per_m }
            })
            .collect();
        body.belt = m.belt.as_ref().map(|b| {
            let point = BodyPoint { seg: b.segment.resolve(&names).expect("validated"), d: b.at_m, e: b.offset_m };
            let p0 = body.kin(&point, &t0, &zero).p;
            let l0 = (p0[0] - b.anchor_m[0]).hypot(p0[1] - b.anchor_m[1]);
            BeltLine {
                point,
                anchor: [b.anchor_m[0], b.anchor_m[1]],
                k: b.stiffness_n_per_m,
                c: b.damping_ns_per_m,
                rest_m: l0 + b.slack_m,
                table: b.retraction_m.clone(),
            }
        });
        body
    }

    /// Number of switching elements (contacts, then the belt).
    pub fn elements(&self) -> usize {
        self.walls.len() + usize::from(self.belt.is_some())
    }

    #[inline]
    fn kin(&self, pt: &BodyPoint, tr: &Trig<N>, w: &SVector<f64, N>) -> PointKin<N> {
        let mut p = [0.0; 2];
        let mut jac = [[0.0; 2]; N];
        let mut v = [0.0; 2];
        for j in 0..pt.seg {
            let l = self.lengths[j];
            p[0] += l * tr.s[j];
            p[1] += l * tr.c[j];
            jac[j] = [l * tr.c[j], -l * tr.s[j]];
            v[0] += jac[j][0] * w[j];
            v[1] += jac[j][1] * w[j];
        }
        let s = pt.seg;
        let (sn, cs) = (tr.s[s], tr.c[s]);
        p[0] += pt.d * sn + pt.e * cs;
        p[1] += pt.d * cs - pt.e * sn;
        // d/dphi of d u + e n = d n - e u.
        jac[s] = [pt.d * cs - pt.e * sn, -pt.d * sn - pt.e * cs];
        v[0] += jac[s][0] * w[s];
        v[1] += jac[s][1] * w[s];
        PointKin { p, jac, v }
    }

    /// Switching function of element `i` at time `t`: positive while it transmits force.
    #[inline]
    pub fn switching(&self, i: usize, t: f64, tr: &Trig<N>, w: &SVector<f64, N>) -> f64 {
        if i < self.walls.len() {
            let wl = &self.walls[i];
            let kn = self.kin(&wl.point, tr, w);
            let delta = wl.nu[0] * kn.p[0] + wl.nu[1] * kn.p[1] - wl.reach_m;
            let rate = wl.nu[0] * kn.v[0] + wl.nu[1] * kn.v[1];
            delta.min(wl.k * delta + wl.c * rate)
        } else {
            let b = self.belt.as_ref().expect("element index in range");
            let (eps, ld) = self.belt_stretch(b, t, tr, w);
            eps.min(b.k * eps + b.c * ld)
        }
    }

    #[inline]
    fn belt_stretch(&self, b: &BeltLine, t: f64, tr: &Trig<N>, w: &SVector<f64, N>) -> (f64, f64) {
        let kn = self.kin(&b.point, tr, w);
        let dx = [kn.p[0] - b.anchor[0], kn.p[1] - b.anchor[1]];
        let l = (dx[0] * dx[0] + dx[1] * dx[1]).sqrt();
        let ld = (dx[0] * kn.v[0] + dx[1] * kn.v[1]) / l;
        (l - b.rest_m + retraction(&b.table, t), ld)
    }

    /// Belt tension in N at time `t` (0 without a belt or while it is slack), from the spec's
    /// formula `max(0, k eps + c L')` while `eps > 0`.
    pub fn belt_tension(&self, t: f64, phi: &SVector<f64, N>, w: &SVector<f64, N>) -> f64 {
        match &self.belt {
            None => 0.0,
            Some(b) => {
                let (eps, ld) = self.belt_stretch(b, t, &Trig::of(phi), w);
                if eps > 0.0 {
                    (b.k * eps + b.c * ld).max(0.0)
                } else {
                    0.0
                }
            }
        }
    }

    /// The mode set (bit `i` = element `i` on) of a state, by the signs of the switching functions.
    pub fn modes_of(&self, t: f64, phi: &SVector<f64, N>, w: &SVector<f64, N>) -> u64 {
        let tr = Trig::of(phi);
        (0..self.elements()).filter(|&i| self.switching(i, t, &tr, w) > 0.0).fold(0u64, |m, i| m | (1 << i))
    }

    /// Generalised forces of passive joints, and of the contacts and the belt in the modes
    /// `modes` (an element that is on acts with its linear law, without the clipping at 0: the
    /// integrator ends the step where the law's sign changes).
    #[inline]
    pub fn generalised(&self, t: f64, tr: &Trig<N>, phi: &SVector<f64, N>, w: &SVector<f64, N>, modes: u64) -> SVector<f64, N> {
        let mut q = SVector::<f64, N>::zeros();
        for sp in &self.springs {
            let k = sp.seg;
            let (th, thd, th0) = if k == 0 { (phi[0], w[0], self.phi0[0]) } else { (phi[k] - phi[k - 1], w[k] - w[k - 1], self.phi0[k] - self.phi0[k - 1]) };
            let x = th - th0;
            let tau = -sp.k * x - sp.k3 * x * x * x - sp.c * thd;
            q[k] += tau;
            if k > 0 {
                q[k - 1] -= tau;
            }
        }
        if modes == 0 {
            return q;
        }
        for (i, wl) in self.walls.iter().enumerate() {
            if modes & (1 << i) == 0 {
                continue;
            }
            let kn = self.kin(&wl.point, tr, w);
            let delta = wl.nu[0] * kn.p[0] + wl.nu[1] * kn.p[1] - wl.reach_m;
            let rate = wl.nu[0] * kn.v[0] + wl.nu[1] * kn.v[1];
            let f = wl.k * delta + wl.c * rate; // F = -f nu
            for j in 0..=wl.point.seg {
                q[j] -= f * (wl.nu[0] * kn.jac[j][0] + wl.nu[1] * kn.jac[j][1]);
            }
        }
        if let Some(b) = &self.belt {
            if modes & (1 << self.walls.len()) != 0 {
                let kn = self.kin(&b.point, tr, w);
                let dx = [kn.p[0] - b.anchor[0], kn.p[1] - b.anchor[1]];
                let l = (dx[0] * dx[0] + dx[1] * dx[1]).sqrt();
                let inv = 1.0 / l;
                let ld = (dx[0] * kn.v[0] + dx[1] * kn.v[1]) * inv;
                let eps = l - b.rest_m + retraction(&b.table, t);
                let tension = b.k * eps + b.c * ld;
                // F = T (A - P)/L: Q_j = -T (P - A) . J_j / L
                for j in 0..=b.point.seg {
                    q[j] -= tension * inv * (dx[0] * kn.jac[j][0] + dx[1] * kn.jac[j][1]);
                }
            }
        }
        q
    }

    /// `phi''` for generalised joint torques `e` in the given modes.
    #[inline]
    #[allow(clippy::too_many_arguments)]
    pub fn acceleration(
        &self,
        t: f64,
        tr: &Trig<N>,
        phi: &SVector<f64, N>,
        w: &SVector<f64, N>,
        a_h_mps2: f64,
        e: &SVector<f64, N>,
        modes: u64,
    ) -> SVector<f64, N> {
        let ch = &self.chain;
        let mut m = nalgebra::SMatrix::<f64, N, N>::zeros();
        let mut rhs = self.generalised(t, tr, phi, w, modes) + e;
        for j in 0..N {
            m[(j, j)] = ch.c[(j, j)] + ch.j[j];
            rhs[j] += ch.g[j] * (ch.gravity_mps2 * tr.s[j] - a_h_mps2 * tr.c[j]);
            for k in (j + 1)..N {
                let cjk = ch.c[(j, k)];
                let cos = tr.c[j] * tr.c[k] + tr.s[j] * tr.s[k];
                let sin = tr.s[j] * tr.c[k] - tr.c[j] * tr.s[k]; // sin(phi_j - phi_k)
                m[(j, k)] = cjk * cos;
                m[(k, j)] = cjk * cos;
                rhs[j] -= cjk * sin * w[k] * w[k];
                rhs[k] += cjk * sin * w[j] * w[j];
            }
        }
        if N == 2 {
            // Closed form with one division.
            let inv = 1.0 / (m[(0, 0)] * m[(1, 1)] - m[(0, 1)] * m[(1, 0)]);
            let x0 = (m[(1, 1)] * rhs[0] - m[(0, 1)] * rhs[1]) * inv;
            let x1 = (m[(0, 0)] * rhs[1] - m[(1, 0)] * rhs[0]) * inv;
            return SVector::<f64, N>::from_fn(|i, _| if i == 0 { x0 } else { x1 });
        }
        solve_spd(m, rhs)
    }

    /// Kinetic, gravitational and passive-spring energy (no vehicle acceleration), J.
    pub fn energy(&self, phi: &SVector<f64, N>, w: &SVector<f64, N>) -> f64 {
        let mut e = self.chain.energy(phi, w);
        for sp in &self.springs {
            let k = sp.seg;
            let x = if k == 0 { phi[0] - self.phi0[0] } else { phi[k] - phi[k - 1] - (self.phi0[k] - self.phi0[k - 1]) };
            e += 0.5 * sp.k * x * x + 0.25 * sp.k3 * x.powi(4);
        }
        e
    }
}
