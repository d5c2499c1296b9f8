//! The 2.5D plant (`../shared/spec/combined.md`): a chain of `n` segments, each with a pitch
//! `theta_k` about the vehicle's y axis followed by a roll `psi_k` about the rotated x axis, in
//! the generalised coordinates `q = (theta_1..theta_n, psi_1..psi_n)` (`Q = 2n`). Lagrange's
//! equations `M(q) q'' + b(q, q') = Q_field(q, a) + Q_blocks + E` with the translational and
//! rotational kinetic energy of the spec, written out analytically:
//!
//! - `u_k = (cos psi sin theta, -sin psi, cos psi cos theta)`, `U_th = du/dtheta`,
//!   `U_ps = du/dpsi`; `c_k = sum_j a_kj u_j` (`a_kj = l_j` below, `s_k` at `k`), so with
//!   `mu_ij = sum_k m_k a_ki a_kj` the translational mass matrix is `mu_ij U_qi . U_qj`;
//! - the rotational part is `J_sag cos^2 psi + J_ax sin^2 psi` on `theta` and `J_lat` on `psi`;
//! - `b_qi = sum_j mu_ij U_qi . A_j` with `A_j = u''_j` at `q'' = 0`, plus the rotational terms
//!   `theta' psi' (J_ax - J_sag) sin 2psi` (theta rows) and `-theta'^2 (J_ax - J_sag) sin 2psi / 2`
//!   (psi rows);
//! - `Q_field_i = gamma_i (-a - g e_z) . U_qi` with `gamma_i = sum_k m_k a_ki`.
//!
//! The blocks: passive joints per plane, plane walls with a 3D direction and a belt with a 3D
//! anchor, each as `F . dP/dq`; contacts and the belt switch as in the planar plant (`min(delta,
//! k delta + c delta')`), the integrator keeping each in a fixed mode over a step.

// The numeric kernels follow the spec's sums over segment indices.
#![allow(clippy::needless_range_loop)]

use crate::modelfile::blocks::retraction;
use crate::modelfile::combined::{offsets, CombinedFile, Segment25};
use crate::signal::Plane;
use nalgebra::{SMatrix, SVector};

/// Mass properties of a 2.5D chain with `n` segments (`Q = 2n` coordinates).
#[derive(Debug, Clone, PartialEq)]
pub struct Chain25<const Q: usize> {
    /// Segments.
    pub n: usize,
    /// `mu_ij = sum_k m_k a_ki a_kj` (n x n, row-major in a Q x Q matrix's top-left block).
    pub mu: SMatrix<f64, Q, Q>,
    /// `gamma_i = sum_k m_k a_ki`.
    pub gamma: SVector<f64, Q>,
    /// Sagittal inertias (first n entries).
    pub j_sag: SVector<f64, Q>,
    /// Lateral inertias.
    pub j_lat: SVector<f64, Q>,
    /// Axial inertias.
    pub j_ax: SVector<f64, Q>,
    /// Gravity, m/s^2.
    pub gravity_mps2: f64,
}

/// Sines and cosines of the coordinates.
#[derive(Debug, Clone, Copy)]
pub struct Trig25<const Q: usize> {
    /// `sin q_i`.
    pub s: SVector<f64, Q>,
    /// `cos q_i`.
    pub c: SVector<f64, Q>,
}

impl<const Q: usize> Trig25<Q> {
    /// Exact sines and cosines.
    #[inline]
    pub fn of(q: &SVector<f64, Q>) -> Self {
        let mut s = SVector::<f64, Q>::zeros();
        let mut c = SVector::<f64, Q>::zeros();
        for i in 0..Q {
            let (a, b) = q[i].sin_cos();
            s[i] = a;
            c[i] = b;
        }
        Trig25 { s, c }
    }
}

#[inline]
fn dot(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Per segment: `u`, `U_th`, `U_ps`.
#[derive(Debug, Clone, Copy, Default)]
pub struct Axes {
    /// The long axis.
    pub u: [f64; 3],
    /// `du/dtheta`.
    pub ut: [f64; 3],
    /// `du/dpsi`.
    pub up: [f64; 3],
}

/// The axes of segment `k` from the sines and cosines.
#[inline]
pub fn axes<const Q: usize>(tr: &Trig25<Q>, n: usize, k: usize) -> Axes {
    let (st, ct, sp, cp) = (tr.s[k], tr.c[k], tr.s[n + k], tr.c[n + k]);
    Axes { u: [cp * st, -sp, cp * ct], ut: [cp * ct, 0.0, -cp * st], up: [-sp * st, -cp, -sp * ct] }
}

/// The axes of every segment of an `n`-segment chain (the first `n = Q / 2` entries).
#[inline]
pub fn all_axes<const Q: usize>(tr: &Trig25<Q>, n: usize) -> [Axes; Q] {
    std::array::from_fn(|k| if k < n { axes(tr, n, k) } else { Axes::default() })
}

/// Segment `s`'s own x and y axes `R_s e_x`, `R_s e_y` and their `theta` derivatives (the
/// `psi` derivatives are `0` and `u`).
#[inline]
fn side_axes<const Q: usize>(tr: &Trig25<Q>, n: usize, s: usize) -> [[f64; 3]; 4] {
    let (st, ct, sp, cp) = (tr.s[s], tr.c[s], tr.s[n + s], tr.c[n + s]);
    [[ct, 0.0, -st], [sp * st, cp, sp * ct], [-st, 0.0, -ct], [sp * ct, 0.0, -sp * st]]
}

/// Per segment the axis' acceleration at `q'' = 0`, `u_tt theta'^2 + 2 u_tp theta' psi' +
/// u_pp psi'^2` (the first `n = Q / 2` entries).
#[inline]
fn velocity_accelerations<const Q: usize>(tr: &Trig25<Q>, w: &SVector<f64, Q>) -> [[f64; 3]; Q] {
    let n = Q / 2;
    let mut acc = [[0.0f64; 3]; Q];
    for j in 0..n {
        let (st, ct, sp, cp) = (tr.s[j], tr.c[j], tr.s[n + j], tr.c[n + j]);
        let (td, pd) = (w[j], w[n + j]);
        let (t2p2, tp2, p2) = (td * td + pd * pd, 2.0 * td * pd, pd * pd);
        // u_tt = (-cp st, 0, -cp ct), u_tp = (-sp ct, 0, sp st), u_pp = (-cp st, sp, -cp ct).
        acc[j] = [-cp * st * t2p2 - sp * ct * tp2, sp * p2, -cp * ct * t2p2 + sp * st * tp2];
    }
    acc
}

impl<const Q: usize> Chain25<Q> {
    /// From the segments (plant or internal model), base first.
    pub fn new(segs: &[Segment25], gravity_mps2: f64) -> Self {
        let n = segs.len();
        assert_eq!(2 * n, Q, "a combined chain of n segments has 2n coordinates");
        let a = |k: usize, j: usize| -> f64 {
            if j < k {
                segs[j].length_m
            } else if j == k {
                segs[k].com_m
            } else {
                0.0
            }
        };
        let mut mu = SMatrix::<f64, Q, Q>::zeros();
        let mut gamma = SVector::<f64, Q>::zeros();
        let (mut j_sag, mut j_lat, mut j_ax) = (SVector::<f64, Q>::zeros(), SVector::<f64, Q>::zeros(), SVector::<f64, Q>::zeros());
        for i in 0..n {
            let [s, l, x] = segs[i].inertias();
            (j_sag[i], j_lat[i], j_ax[i]) = (s, l, x);
            for k in 0..n {
                gamma[i] += segs[k].mass_kg * a(k, i);
                for j in 0..n {
                    mu[(i, j)] += segs[k].mass_kg * a(k, i) * a(k, j);
                }
            }
        }
        Chain25 { n, mu, gamma, j_sag, j_lat, j_ax, gravity_mps2 }
    }

    /// The mass matrix `M(q)`.
    #[inline]
    pub fn mass_matrix(&self, tr: &Trig25<Q>, ax: &[Axes]) -> SMatrix<f64, Q, Q> {
        let n = Q / 2;
        let mut m = SMatrix::<f64, Q, Q>::zeros();
        for i in 0..n {
            let (sp, cp) = (tr.s[n + i], tr.c[n + i]);
            m[(i, i)] = self.mu[(i, i)] * cp * cp + self.j_sag[i] * cp * cp + self.j_ax[i] * sp * sp;
            m[(n + i, n + i)] = self.mu[(i, i)] + self.j_lat[i];
            for j in 0..n {
                let mij = self.mu[(i, j)];
                if j != i {
                    m[(i, j)] = mij * dot(&ax[i].ut, &ax[j].ut);
                    m[(n + i, n + j)] = mij * dot(&ax[i].up, &ax[j].up);
                    m[(i, n + j)] = mij * dot(&ax[i].ut, &ax[j].up);
                    m[(n + j, i)] = m[(i, n + j)];
                } else {
                    m[(i, n + i)] = 0.0;
                    m[(n + i, i)] = 0.0;
                }
            }
        }
        m
    }

    /// The velocity terms `b(q, q')`.
    #[inline]
    pub fn bias(&self, tr: &Trig25<Q>, ax: &[Axes], w: &SVector<f64, Q>) -> SVector<f64, Q> {
        let n = Q / 2;
        let mut acc = [[0.0f64; 3]; 8];
        for j in 0..n {
            let (st, ct, sp, cp) = (tr.s[j], tr.c[j], tr.s[n + j], tr.c[n + j]);
            let (td, pd) = (w[j], w[n + j]);
            let (t2, tp2, p2) = (td * td, 2.0 * td * pd, pd * pd);
            // u_tt = (-cp st, 0, -cp ct), u_tp = (-sp ct, 0, sp st), u_pp = (-cp st, sp, -cp ct).
            acc[j] = [-cp * st * (t2 + p2) - sp * ct * tp2, sp * p2, -cp * ct * (t2 + p2) + sp * st * tp2];
        }
        let mut b = SVector::<f64, Q>::zeros();
        for i in 0..n {
            let mut bi = [0.0; 3];
            for j in 0..n {
                let mij = self.mu[(i, j)];
                for d in 0..3 {
                    bi[d] += mij * acc[j][d];
                }
            }
            let s2 = 2.0 * tr.s[n + i] * tr.c[n + i];
            let dj = self.j_ax[i] - self.j_sag[i];
            b[i] = dot(&ax[i].ut, &bi) + w[i] * w[n + i] * dj * s2;
            b[n + i] = dot(&ax[i].up, &bi) - 0.5 * w[i] * w[i] * dj * s2;
        }
        b
    }

    /// The field's generalised force `Q_field(q, a)` for `a = (a_x, a_y, 0)` and gravity.
    #[inline]
    pub fn field(&self, ax: &[Axes], a_x: f64, a_y: f64) -> SVector<f64, Q> {
        self.field_of(ax, [-a_x, -a_y, -self.gravity_mps2])
    }

    /// The generalised force of a uniform field of specific force `f` (m/s^2, vehicle axes) on
    /// every segment's mass.
    #[inline]
    pub fn field_of(&self, ax: &[Axes], f: [f64; 3]) -> SVector<f64, Q> {
        let n = Q / 2;
        let mut q = SVector::<f64, Q>::zeros();
        for i in 0..n {
            q[i] = self.gamma[i] * dot(&f, &ax[i].ut);
            q[n + i] = self.gamma[i] * dot(&f, &ax[i].up);
        }
        q
    }

    /// `M(q)` and `Q_field(q, f) - b(q, q')` in one pass, for a uniform field of specific force
    /// `f` (m/s^2, vehicle axes) on every segment's mass: the form the integrator solves. With
    /// `A_j = u''_j` at `q'' = 0`, row `q_i` of the right-hand side is
    /// `U_qi . (gamma_i f - sum_j mu_ij A_j)` minus the rotational velocity terms, so the bias
    /// and the field share one dot product per row ([`Chain25::mass_matrix`],
    /// [`Chain25::bias`] and [`Chain25::field_of`] are the same terms one by one).
    #[inline(always)]
    pub fn mass_and_rhs(&self, tr: &Trig25<Q>, ax: &[Axes; Q], w: &SVector<f64, Q>, f: [f64; 3]) -> (SMatrix<f64, Q, Q>, SVector<f64, Q>) {
        let n = Q / 2;
        let acc = velocity_accelerations(tr, w);
        let mut m = SMatrix::<f64, Q, Q>::zeros();
        let mut r = SVector::<f64, Q>::zeros();
        for i in 0..n {
            let g = self.gamma[i];
            let mut bi = [g * f[0], g * f[1], g * f[2]];
            for j in 0..n {
                let mij = self.mu[(i, j)];
                for d in 0..3 {
                    bi[d] -= mij * acc[j][d];
                }
            }
            let (sp, cp) = (tr.s[n + i], tr.c[n + i]);
            let rot = (self.j_ax[i] - self.j_sag[i]) * 2.0 * sp * cp;
            let (a, b) = (&ax[i].ut, &ax[i].up);
            // U_th has no y component.
            r[i] = a[0] * bi[0] + a[2] * bi[2] - w[i] * w[n + i] * rot;
            r[n + i] = dot(b, &bi) + 0.5 * w[i] * w[i] * rot;
            m[(i, i)] = (self.mu[(i, i)] + self.j_sag[i]) * cp * cp + self.j_ax[i] * sp * sp;
            m[(n + i, n + i)] = self.mu[(i, i)] + self.j_lat[i];
            for j in (i + 1)..n {
                let mij = self.mu[(i, j)];
                let (c, d) = (&ax[j].ut, &ax[j].up);
                let tt = mij * (a[0] * c[0] + a[2] * c[2]);
                let pp = mij * dot(b, d);
                let tp = mij * (a[0] * d[0] + a[2] * d[2]);
                let pt = mij * (b[0] * c[0] + b[2] * c[2]);
                (m[(i, j)], m[(j, i)]) = (tt, tt);
                (m[(n + i, n + j)], m[(n + j, n + i)]) = (pp, pp);
                (m[(i, n + j)], m[(n + j, i)]) = (tp, tp);
                (m[(n + i, j)], m[(j, n + i)]) = (pt, pt);
            }
        }
        (m, r)
    }

    /// `M(q) v + b(q, q') - Q_field(q, f)`: the computed-torque command of this chain as its
    /// internal model, in one pass (row `q_i`: `U_qi . (sum_j mu_ij u''_j - gamma_i f)` plus the
    /// rotational terms, `u''_j` the axes' accelerations at `q'' = v`), without forming `M`.
    #[inline(always)]
    pub fn inverse_dynamics(&self, tr: &Trig25<Q>, ax: &[Axes; Q], w: &SVector<f64, Q>, v: &SVector<f64, Q>, f: [f64; 3]) -> SVector<f64, Q> {
        let n = Q / 2;
        let mut acc = velocity_accelerations(tr, w);
        for j in 0..n {
            let (a, b) = (&ax[j].ut, &ax[j].up);
            for d in 0..3 {
                acc[j][d] += a[d] * v[j] + b[d] * v[n + j];
            }
        }
        let mut e = SVector::<f64, Q>::zeros();
        for i in 0..n {
            let g = self.gamma[i];
            let mut bi = [-g * f[0], -g * f[1], -g * f[2]];
            for j in 0..n {
                let mij = self.mu[(i, j)];
                for d in 0..3 {
                    bi[d] += mij * acc[j][d];
                }
            }
            let (sp, cp) = (tr.s[n + i], tr.c[n + i]);
            let rot = (self.j_ax[i] - self.j_sag[i]) * 2.0 * sp * cp;
            let (a, b) = (&ax[i].ut, &ax[i].up);
            e[i] = a[0] * bi[0] + a[2] * bi[2] + (self.j_sag[i] * cp * cp + self.j_ax[i] * sp * sp) * v[i] + w[i] * w[n + i] * rot;
            e[n + i] = dot(b, &bi) + self.j_lat[i] * v[n + i] - 0.5 * w[i] * w[i] * rot;
        }
        e
    }

    /// Kinetic energy.
    pub fn kinetic(&self, q: &SVector<f64, Q>, w: &SVector<f64, Q>) -> f64 {
        let tr = Trig25::of(q);
        let ax: Vec<Axes> = (0..self.n).map(|k| axes(&tr, self.n, k)).collect();
        0.5 * w.dot(&(self.mass_matrix(&tr, &ax) * w))
    }

    /// Kinetic plus gravitational energy (no vehicle acceleration), J.
    pub fn energy(&self, q: &SVector<f64, Q>, w: &SVector<f64, Q>) -> f64 {
        let tr = Trig25::of(q);
        let pot: f64 = (0..self.n).map(|i| self.gamma[i] * self.gravity_mps2 * axes(&tr, self.n, i).u[2]).sum();
        self.kinetic(q, w) + pot
    }
}

/// The passive joints as rows: the coefficients of row `r` (zero without a joint there) and its
/// rest joint angle `x0` (`q0_r`, or `q0_r - q0_(r-1)` above the base). The torques of all rows
/// are then a few vector operations.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpringRows<const Q: usize> {
    /// Linear stiffness per row, N m/rad.
    pub k: SVector<f64, Q>,
    /// Cubic stiffness per row, N m/rad^3.
    pub k3: SVector<f64, Q>,
    /// Damping per row, N m s/rad.
    pub c: SVector<f64, Q>,
    /// Rest joint angle per row, rad.
    pub x0: SVector<f64, Q>,
    /// Whether any row has a joint.
    pub any: bool,
}

/// Joint angles from coordinates, plane by plane: `q_r` at the base rows (`0`, `n`), `q_r -
/// q_(r-1)` above.
#[inline(always)]
fn joint_angles<const Q: usize>(q: &SVector<f64, Q>) -> SVector<f64, Q> {
    let n = Q / 2;
    let mut x = *q;
    for r in (1..Q).rev() {
        if r != n {
            x[r] -= q[r - 1];
        }
    }
    x
}

/// A switching element's geometry at one posture (a function of `q` alone): its `gap` (a
/// contact's `nu . P - reach`, the belt's length `L`) and `proj[r] = v . dP/dq_r` (`v` the
/// contact's direction, the belt's `P - anchor`; zero on the rows that do not move the point).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ElementGeo<const Q: usize> {
    /// Gap (contact), m, or length (belt), m.
    pub gap: f64,
    /// Projections on the coordinate rows.
    pub proj: [f64; Q],
}

/// The sines and cosines of a posture and the segments' axes from them.
#[derive(Debug, Clone, Copy)]
pub struct Posture<const Q: usize> {
    /// Sines and cosines.
    pub tr: Trig25<Q>,
    /// Axes per row ([`all_axes`]).
    pub ax: [Axes; Q],
}

/// A point fixed on a segment: `P = p_(s-1) + d u_s + ox R_s e_x + oy R_s e_y`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Point25 {
    /// Segment, 0-based.
    pub seg: usize,
    /// Along the axis, m.
    pub d: f64,
    /// Along the segment's x axis, m.
    pub ox: f64,
    /// Along its y axis, m.
    pub oy: f64,
}

/// A plane wall.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wall25 {
    /// The contact point.
    pub point: Point25,
    /// Unit vector from the body into the wall.
    pub nu: [f64; 3],
    /// `nu . P0 + gap`.
    pub reach_m: f64,
    /// Stiffness, N/m.
    pub k: f64,
    /// Damping, N s/m.
    pub c: f64,
}

/// The belt.
#[derive(Debug, Clone, PartialEq)]
pub struct Belt3 {
    /// The belt point.
    pub point: Point25,
    /// The anchor, m.
    pub anchor: [f64; 3],
    /// Stiffness, N/m.
    pub k: f64,
    /// Damping on `L'`, N s/m.
    pub c: f64,
    /// `L0 + slack`.
    pub rest_m: f64,
    /// Retraction table.
    pub table: Vec<Vec<f64>>,
}

/// The 2.5D plant with its blocks.
#[derive(Debug, Clone, PartialEq)]
pub struct Body25<const Q: usize> {
    /// The chain.
    pub chain: Chain25<Q>,
    /// Joint-to-joint lengths (first n entries), m.
    pub lengths: SVector<f64, Q>,
    /// Initial coordinates, rad.
    pub q0: SVector<f64, Q>,
    /// The passive joints, row by row (at most one per row and plane: validated).
    pub springs: SpringRows<Q>,
    /// Contacts (elements 0..walls.len()).
    pub walls: Vec<Wall25>,
    /// The belt (element walls.len()).
    pub belt: Option<Belt3>,
}

/// Position, Jacobian (`dP/dq`, 3 x Q) and velocity of a body point.
pub struct PointKin25<const Q: usize> {
    /// Position.
    pub p: [f64; 3],
    /// Jacobian columns.
    pub jac: [[f64; 3]; Q],
    /// Velocity.
    pub v: [f64; 3],
}

impl<const Q: usize> Body25<Q> {
    /// The plant of a (validated) combined model file.
    pub fn new(m: &CombinedFile) -> Self {
        let n = m.segments.len();
        let chain = Chain25::<Q>::new(&m.segments, m.gravity_mps2);
        let lengths = SVector::<f64, Q>::from_fn(|k, _| if k < n { m.segments[k].length_m } else { 0.0 });
        let q0 = SVector::<f64, Q>::from_fn(|i, _| if i < n { m.segments[i].initial_deg()[0] } else { m.segments[i - n].initial_deg()[1] }.to_radians());
        let names = m.names();
        let mut springs = SpringRows { k: SVector::zeros(), k3: SVector::zeros(), c: SVector::zeros(), x0: joint_angles(&q0), any: false };
        for p in m.passive.iter().flatten() {
            let k = p.joint.resolve(&names).expect("validated");
            let planes: &[Plane] = match p.plane {
                Some(Plane::Sagittal) => &[Plane::Sagittal],
                Some(Plane::Lateral) => &[Plane::Lateral],
                None => &[Plane::Sagittal, Plane::Lateral],
            };
            for pl in planes {
                let row = if *pl == Plane::Sagittal { k } else { n + k };
                (springs.k[row], springs.k3[row], springs.c[row]) = (p.stiffness_nm_per_rad, p.cubic_nm_per_rad3, p.damping_nms_per_rad);
                springs.any = true;
            }
        }
        let mut body = Body25 { chain, lengths, q0, springs, walls: Vec::new(), belt: None };
        let tr0 = Trig25::of(&q0);
        let zero = SVector::<f64, Q>::zeros();
        body.walls = m
            .contacts
            .iter()
            .flatten()
            .map(|c| {
                let [ox, oy] = offsets(c.offset_m, c.offset_x_m, c.offset_y_m);
                let point = Point25 { seg: c.segment.resolve(&names).expect("validated"), d: c.at_m, ox, oy };
                let t = c.toward.as_ref().expect("validated");
                let norm = (t[0] * t[0] + t[1] * t[1] + t[2] * t[2]).sqrt();
                let nu = [t[0] / norm, t[1] / norm, t[2] / norm];
                let p0 = body.kin(&point, &tr0, &zero).p;
                Wall25 { point, nu, reach_m: dot(&nu, &p0) + c.gap_m, k: c.stiffness_n_per_m, c: c.damping_ns_per_m }
            })
            .collect();
        body.belt = m.belt.as_ref().map(|b| {
            let [ox, oy] = offsets(b.offset_m, b.offset_x_m, b.offset_y_m);
            let point = Point25 { seg: b.segment.resolve(&names).expect("validated"), d: b.at_m, ox, oy };
            let p0 = body.kin(&point, &tr0, &zero).p;
            let anchor = [b.anchor_m[0], b.anchor_m[1], b.anchor_m[2]];
            let l0 = (0..3).map(|i| (p0[i] - anchor[i]).powi(2)).sum::<f64>().sqrt();
            Belt3 { point, anchor, k: b.stiffness_n_per_m, c: b.damping_ns_per_m, rest_m: l0 + b.slack_m, table: b.retraction_m.clone() }
        });
        body
    }

    /// Segments (`Q / 2`, a constant of the type: the kernels' loops unroll).
    #[inline]
    pub const fn n(&self) -> usize {
        Q / 2
    }

    /// Number of switching elements (contacts, then the belt).
    pub fn elements(&self) -> usize {
        self.walls.len() + usize::from(self.belt.is_some())
    }

    /// Kinematics of a body point.
    #[inline]
    pub fn kin(&self, pt: &Point25, tr: &Trig25<Q>, w: &SVector<f64, Q>) -> PointKin25<Q> {
        let n = self.n();
        let mut p = [0.0; 3];
        let mut jac = [[0.0; 3]; Q];
        for j in 0..pt.seg {
            let a = axes(tr, n, j);
            let l = self.lengths[j];
            for d in 0..3 {
                p[d] += l * a.u[d];
                jac[j][d] = l * a.ut[d];
                jac[n + j][d] = l * a.up[d];
            }
        }
        let s = pt.seg;
        let a = axes(tr, n, s);
        let [ex, ey, dex_dt, dey_dt] = side_axes(tr, n, s);
        for d in 0..3 {
            p[d] += pt.d * a.u[d] + pt.ox * ex[d] + pt.oy * ey[d];
            jac[s][d] = pt.d * a.ut[d] + pt.ox * dex_dt[d] + pt.oy * dey_dt[d];
            jac[n + s][d] = pt.d * a.up[d] + pt.oy * a.u[d];
        }
        let mut v = [0.0; 3];
        for j in (0..=s).chain(n..=n + s) {
            for d in 0..3 {
                v[d] += jac[j][d] * w[j];
            }
        }
        PointKin25 { p, jac, v }
    }

    /// Switching function of element `i`: positive while it transmits force.
    #[inline]
    pub fn switching(&self, i: usize, t: f64, tr: &Trig25<Q>, w: &SVector<f64, Q>) -> f64 {
        self.switching_ax(i, t, tr, &all_axes(tr, self.n()), w)
    }

    /// [`Body25::switching`] with the axes `ax` of `tr` at hand.
    #[inline(always)]
    pub fn switching_ax(&self, i: usize, t: f64, tr: &Trig25<Q>, ax: &[Axes; Q], w: &SVector<f64, Q>) -> f64 {
        self.switching_of(i, t, &self.element_geo(i, tr, ax), w)
    }

    /// [`Body25::switching`] from element `i`'s geometry at the posture.
    #[inline(always)]
    pub fn switching_of(&self, i: usize, t: f64, geo: &ElementGeo<Q>, w: &SVector<f64, Q>) -> f64 {
        if i < self.walls.len() {
            let wl = &self.walls[i];
            let rate = Self::rate(wl.point.seg, &geo.proj, w);
            let delta = geo.gap;
            delta.min(wl.k * delta + wl.c * rate)
        } else {
            let b = self.belt.as_ref().expect("element index in range");
            let l = geo.gap;
            let rate = Self::rate(b.point.seg, &geo.proj, w);
            let eps = l - b.rest_m + retraction(&b.table, t);
            eps.min(b.k * eps + b.c * (rate / l))
        }
    }

    /// Element `i`'s geometry at the posture of `tr` (axes `ax`): a function of `q` alone.
    #[inline(always)]
    pub fn element_geo(&self, i: usize, tr: &Trig25<Q>, ax: &[Axes; Q]) -> ElementGeo<Q> {
        if i < self.walls.len() {
            let wl = &self.walls[i];
            let (p, cols) = self.point_columns(&wl.point, tr, ax);
            ElementGeo { gap: dot(&wl.nu, &p) - wl.reach_m, proj: Self::project(wl.point.seg, &wl.nu, &cols) }
        } else {
            let b = self.belt.as_ref().expect("element index in range");
            let (p, cols) = self.point_columns(&b.point, tr, ax);
            let dx = [p[0] - b.anchor[0], p[1] - b.anchor[1], p[2] - b.anchor[2]];
            ElementGeo { gap: dot(&dx, &dx).sqrt(), proj: Self::project(b.point.seg, &dx, &cols) }
        }
    }

    #[inline]
    fn belt_stretch(&self, b: &Belt3, t: f64, tr: &Trig25<Q>, w: &SVector<f64, Q>) -> (f64, f64, PointKin25<Q>, [f64; 3], f64) {
        let kn = self.kin(&b.point, tr, w);
        let dx = [kn.p[0] - b.anchor[0], kn.p[1] - b.anchor[1], kn.p[2] - b.anchor[2]];
        let l = dot(&dx, &dx).sqrt();
        let ld = dot(&dx, &kn.v) / l;
        (l - b.rest_m + retraction(&b.table, t), ld, kn, dx, l)
    }

    /// Belt tension, N (`max(0, k eps + c L')` while `eps > 0`, else 0).
    pub fn belt_tension(&self, t: f64, q: &SVector<f64, Q>, w: &SVector<f64, Q>) -> f64 {
        match &self.belt {
            None => 0.0,
            Some(b) => {
                let (eps, ld, ..) = self.belt_stretch(b, t, &Trig25::of(q), w);
                if eps > 0.0 {
                    (b.k * eps + b.c * ld).max(0.0)
                } else {
                    0.0
                }
            }
        }
    }

    /// Modes (bit `i`: element `i` on) of a state.
    pub fn modes_of(&self, t: f64, q: &SVector<f64, Q>, w: &SVector<f64, Q>) -> u64 {
        let tr = Trig25::of(q);
        (0..self.elements()).filter(|&i| self.switching(i, t, &tr, w) > 0.0).fold(0u64, |m, i| m | (1 << i))
    }

    /// Position of a body point and the columns `dP/dq` of the rows that move it: `theta_j` in
    /// `cols[j]` and `psi_j` in `cols[n + j]` for `j <= seg` (the others zero).
    #[inline(always)]
    fn point_columns(&self, pt: &Point25, tr: &Trig25<Q>, ax: &[Axes; Q]) -> ([f64; 3], [[f64; 3]; Q]) {
        let n = Q / 2;
        let mut p = [0.0; 3];
        let mut cols = [[0.0; 3]; Q];
        for j in 0..n {
            if j >= pt.seg {
                break;
            }
            let l = self.lengths[j];
            for d in 0..3 {
                p[d] += l * ax[j].u[d];
                cols[j][d] = l * ax[j].ut[d];
                cols[n + j][d] = l * ax[j].up[d];
            }
        }
        let s = pt.seg;
        let a = &ax[s];
        let [ex, ey, dex_dt, dey_dt] = side_axes(tr, n, s);
        for d in 0..3 {
            p[d] += pt.d * a.u[d] + pt.ox * ex[d] + pt.oy * ey[d];
            cols[s][d] = pt.d * a.ut[d] + pt.ox * dex_dt[d] + pt.oy * dey_dt[d];
            cols[n + s][d] = pt.d * a.up[d] + pt.oy * a.u[d];
        }
        (p, cols)
    }

    /// Passive-joint torques into `g`: `tau_r = -k x - k3 x^3 - c x'` of each row's joint
    /// angle `x` from rest, acting on row `r` and, above the base, back on row `r - 1`.
    #[inline(always)]
    fn add_springs(&self, q: &SVector<f64, Q>, w: &SVector<f64, Q>, g: &mut SVector<f64, Q>) {
        let sp = &self.springs;
        if !sp.any {
            return;
        }
        let n = Q / 2;
        let x = joint_angles(q) - sp.x0;
        let xd = joint_angles(w);
        let tau = SVector::<f64, Q>::from_fn(|r, _| -sp.k[r] * x[r] - sp.k3[r] * x[r] * x[r] * x[r] - sp.c[r] * xd[r]);
        *g += tau;
        for r in 1..Q {
            if r != n {
                g[r - 1] -= tau[r];
            }
        }
    }

    /// The generalised force `-f v . dP/dq` of a force `-f v` on a point with columns `cols`
    /// (rows `j <= seg`, `n + j`), into `g`; `proj[r] = v . dP/dq_r` as computed first.
    #[inline]
    fn push_along(seg: usize, proj: &[f64; Q], f: f64, g: &mut SVector<f64, Q>) {
        let n = Q / 2;
        for j in 0..n {
            if j > seg {
                break;
            }
            g[j] -= f * proj[j];
            g[n + j] -= f * proj[n + j];
        }
    }

    /// `v . dP/dq_r` for the rows moving a point on segment `seg` (the others zero).
    #[inline(always)]
    fn project(seg: usize, v: &[f64; 3], cols: &[[f64; 3]; Q]) -> [f64; Q] {
        let n = Q / 2;
        let mut proj = [0.0; Q];
        for j in 0..n {
            if j > seg {
                break;
            }
            for r in [j, n + j] {
                proj[r] = dot(v, &cols[r]);
            }
        }
        proj
    }

    /// `v . P'` from the projections `proj` of a point on segment `seg` and the rates `w`.
    #[inline(always)]
    fn rate(seg: usize, proj: &[f64; Q], w: &SVector<f64, Q>) -> f64 {
        let n = Q / 2;
        let mut rate = 0.0;
        for j in 0..n {
            if j > seg {
                break;
            }
            for r in [j, n + j] {
                rate += proj[r] * w[r];
            }
        }
        rate
    }

    /// The blocks' generalised forces with the axes `ax` of `tr` at hand, and the elements'
    /// geometry too where `geo` holds it (computed here otherwise).
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn generalised_ax(
        &self,
        t: f64,
        tr: &Trig25<Q>,
        ax: &[Axes; Q],
        geo: Option<&[ElementGeo<Q>]>,
        q: &SVector<f64, Q>,
        w: &SVector<f64, Q>,
        modes: u64,
        g: &mut SVector<f64, Q>,
    ) {
        self.add_springs(q, w, g);
        if modes == 0 {
            return;
        }
        let geo_of = |i: usize| match geo {
            Some(v) => v[i],
            None => self.element_geo(i, tr, ax),
        };
        for (i, wl) in self.walls.iter().enumerate() {
            if modes & (1 << i) == 0 {
                continue;
            }
            let e = geo_of(i);
            let rate = Self::rate(wl.point.seg, &e.proj, w);
            let f = wl.k * e.gap + wl.c * rate;
            Self::push_along(wl.point.seg, &e.proj, f, g);
        }
        if let Some(b) = &self.belt {
            let i = self.walls.len();
            if modes & (1 << i) != 0 {
                let e = geo_of(i);
                let l = e.gap;
                let inv_l = 1.0 / l;
                let rate = Self::rate(b.point.seg, &e.proj, w);
                let eps = l - b.rest_m + retraction(&b.table, t);
                let tension = b.k * eps + b.c * rate * inv_l;
                Self::push_along(b.point.seg, &e.proj, tension * inv_l, g);
            }
        }
    }

    /// The blocks' generalised forces term by term from the point Jacobians ([`Body25::kin`]):
    /// the reference the fused blocks of [`Body25::acceleration`] are checked against.
    pub fn generalised_term_by_term(&self, t: f64, tr: &Trig25<Q>, q: &SVector<f64, Q>, w: &SVector<f64, Q>, modes: u64) -> SVector<f64, Q> {
        let mut g = SVector::<f64, Q>::zeros();
        self.add_springs(q, w, &mut g);
        let n = self.n();
        for (i, wl) in self.walls.iter().enumerate() {
            if modes & (1 << i) == 0 {
                continue;
            }
            let kn = self.kin(&wl.point, tr, w);
            let delta = dot(&wl.nu, &kn.p) - wl.reach_m;
            let f = wl.k * delta + wl.c * dot(&wl.nu, &kn.v);
            for j in (0..=wl.point.seg).chain(n..=n + wl.point.seg) {
                g[j] -= f * dot(&wl.nu, &kn.jac[j]);
            }
        }
        if let Some(b) = &self.belt {
            if modes & (1 << self.walls.len()) != 0 {
                let (eps, ld, kn, dx, l) = self.belt_stretch(b, t, tr, w);
                let tension = b.k * eps + b.c * ld;
                for j in (0..=b.point.seg).chain(n..=n + b.point.seg) {
                    g[j] -= tension / l * dot(&dx, &kn.jac[j]);
                }
            }
        }
        g
    }

    /// `q''` for generalised torques `e` in `modes`, under `a = (a_x, a_y)`.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    pub fn acceleration(
        &self,
        t: f64,
        tr: &Trig25<Q>,
        q: &SVector<f64, Q>,
        w: &SVector<f64, Q>,
        a_x: f64,
        a_y: f64,
        e: &SVector<f64, Q>,
        modes: u64,
    ) -> SVector<f64, Q> {
        self.acceleration_at(t, &Posture { tr: *tr, ax: all_axes(tr, self.n()) }, None, q, w, a_x, a_y, e, modes)
    }

    /// [`Body25::acceleration`] at a posture whose axes are at hand, and the elements'
    /// geometry too where `geo` holds it (the same numbers, computed once).
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    pub fn acceleration_at(
        &self,
        t: f64,
        pos: &Posture<Q>,
        geo: Option<&[ElementGeo<Q>]>,
        q: &SVector<f64, Q>,
        w: &SVector<f64, Q>,
        a_x: f64,
        a_y: f64,
        e: &SVector<f64, Q>,
        modes: u64,
    ) -> SVector<f64, Q> {
        let (tr, ax) = (&pos.tr, &pos.ax);
        let (m, mut rhs) = self.chain.mass_and_rhs(tr, ax, w, [-a_x, -a_y, -self.chain.gravity_mps2]);
        rhs += e;
        if self.springs.any || modes != 0 {
            self.generalised_ax(t, tr, ax, geo, q, w, modes, &mut rhs);
        }
        solve(m, rhs)
    }

    /// [`Body25::acceleration`] from the terms of the module's header one by one (`M`, `b`,
    /// `Q_field` and the blocks through the point Jacobians): the reference the fused kernel is
    /// checked against.
    #[allow(clippy::too_many_arguments)]
    pub fn acceleration_term_by_term(
        &self,
        t: f64,
        tr: &Trig25<Q>,
        q: &SVector<f64, Q>,
        w: &SVector<f64, Q>,
        a_x: f64,
        a_y: f64,
        e: &SVector<f64, Q>,
        modes: u64,
    ) -> SVector<f64, Q> {
        let n = self.n();
        let ax = all_axes(tr, n);
        let ax = &ax[..n];
        let ch = &self.chain;
        let rhs = ch.field(ax, a_x, a_y) - ch.bias(tr, ax, w) + e + self.generalised_term_by_term(t, tr, q, w, modes);
        crate::model::solve_spd(ch.mass_matrix(tr, ax), rhs)
    }

    /// `M(q)^-1 Q_a`: the accelerations of the vehicle load `(a_x, a_y)` alone (no gravity,
    /// bias, control or block), the part of the closed loop a perfect computed-torque
    /// controller leaves uncompensated before it perceives the load.
    #[inline(always)]
    pub fn load_response(&self, tr: &Trig25<Q>, a_x: f64, a_y: f64) -> SVector<f64, Q> {
        let n = self.n();
        let ax = all_axes(tr, n);
        let ax = &ax[..n];
        let ch = &self.chain;
        solve(ch.mass_matrix(tr, ax), ch.field_of(ax, [-a_x, -a_y, 0.0]))
    }

    /// Energy without vehicle acceleration: kinetic, gravitational and spring, J.
    pub fn energy(&self, q: &SVector<f64, Q>, w: &SVector<f64, Q>) -> f64 {
        let mut e = self.chain.energy(q, w);
        let sp = &self.springs;
        let x = joint_angles(q) - sp.x0;
        for r in (0..Q).filter(|&r| sp.k[r] != 0.0 || sp.k3[r] != 0.0) {
            e += 0.5 * sp.k[r] * x[r] * x[r] + 0.25 * sp.k3[r] * x[r].powi(4);
        }
        e
    }
}

/// Solve `m x = r` for a symmetric positive definite `m`: an in-place `L D L^T` factorisation
/// (no square roots; one division per column), Gaussian elimination where rounding makes a pivot
/// non-positive (the mass matrix is SPD).
#[inline(always)]
pub fn solve<const Q: usize>(m: SMatrix<f64, Q, Q>, r: SVector<f64, Q>) -> SVector<f64, Q> {
    // l[(i, k)], i > k: the unit lower factor; dinv[j] = 1 / D_j.
    let mut l = m;
    let mut dinv = [0.0f64; Q];
    for j in 0..Q {
        // l[(j, k)] holds L_jk D_k until row j is finished; turn it into L_jk.
        let mut d = m[(j, j)];
        for k in 0..j {
            let ljk_d = l[(j, k)];
            let ljk = ljk_d * dinv[k];
            d -= ljk * ljk_d;
            l[(j, k)] = ljk;
        }
        if d.is_nan() || d <= 0.0 {
            return crate::model::solve_spd(m, r);
        }
        dinv[j] = 1.0 / d;
        for i in (j + 1)..Q {
            let mut s = m[(i, j)];
            for k in 0..j {
                s -= l[(i, k)] * l[(j, k)];
            }
            l[(i, j)] = s; // L_ij D_j
        }
    }
    let mut x = r;
    for i in 0..Q {
        let mut s = x[i];
        for k in 0..i {
            s -= l[(i, k)] * x[k];
        }
        x[i] = s;
    }
    for i in (0..Q).rev() {
        let mut s = x[i] * dinv[i];
        for k in (i + 1)..Q {
            s -= l[(k, i)] * x[k];
        }
        x[i] = s;
    }
    x
}

/// The measured angles of every segment from the coordinates: `pitch = atan2(u_x, u_z)`,
/// `roll = atan2(-u_y, u_z)`, rad, in the order `[pitch_1, roll_1, pitch_2, roll_2, ...]`.
#[inline]
pub fn projected<const Q: usize>(q: &SVector<f64, Q>) -> SVector<f64, Q> {
    let n = Q / 2;
    let mut out = SVector::<f64, Q>::zeros();
    for k in 0..n {
        let (st, ct) = q[k].sin_cos();
        let (sp, cp) = q[n + k].sin_cos();
        let uz = cp * ct;
        out[2 * k] = (cp * st).atan2(uz);
        out[2 * k + 1] = sp.atan2(uz);
    }
    out
}
