//! The plant: a planar chain of rigid segments in an inertial field (`../shared/spec/model.md`,
//! "The chain"), as precomputed coefficients of its equations of motion, and the [`Plant`] side
//! of the plant/controller interface.

use crate::modelfile::{InternalSegment, Segment};
use nalgebra::{SMatrix, SVector};

pub mod body;
pub mod combined;

/// Mass properties of a chain, with the configuration-independent coefficients of the equations
/// of motion precomputed: `C_jk`, `G_j` and `J_j` of the spec.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Chain<const N: usize> {
    /// `C_jk` of the spec.
    pub c: SMatrix<f64, N, N>,
    /// `G_j` of the spec.
    pub g: SVector<f64, N>,
    /// `J_j`: inertias about the centres of mass, kg m^2.
    pub j: SVector<f64, N>,
    /// Gravity, m/s^2.
    pub gravity_mps2: f64,
}

impl<const N: usize> Chain<N> {
    /// From (mass, length, com, inertia) per segment, base first.
    // The loops follow the spec's sums over segment indices i, j, k.
    #[allow(clippy::needless_range_loop)]
    pub fn new(mlsj: &[(f64, f64, f64, f64)], gravity_mps2: f64) -> Self {
        assert_eq!(mlsj.len(), N, "segment count must equal the chain dimension");
        // L_ij = l_j if j < i, s_i if j == i, 0 otherwise.
        let lij = |i: usize, j: usize| -> f64 {
            if j < i {
                mlsj[j].1
            } else if j == i {
                mlsj[i].2
            } else {
                0.0
            }
        };
        let mut c = SMatrix::<f64, N, N>::zeros();
        let mut g = SVector::<f64, N>::zeros();
        let mut jv = SVector::<f64, N>::zeros();
        for j in 0..N {
            jv[j] = mlsj[j].3;
            for i in j..N {
                g[j] += mlsj[i].0 * lij(i, j);
            }
            for k in 0..N {
                for i in j.max(k)..N {
                    c[(j, k)] += mlsj[i].0 * lij(i, j) * lij(i, k);
                }
            }
        }
        Chain { c, g, j: jv, gravity_mps2 }
    }

    /// The chain of the plant's segments.
    pub fn from_segments(segs: &[Segment], gravity_mps2: f64) -> Self {
        let v: Vec<_> = segs.iter().map(|s| (s.mass_kg, s.length_m, s.com_m, s.inertia_kgm2)).collect();
        Self::new(&v, gravity_mps2)
    }

    /// The chain of an internal model's segments.
    pub fn from_internal(segs: &[InternalSegment], gravity_mps2: f64) -> Self {
        let v: Vec<_> = segs.iter().map(|s| (s.mass_kg, s.length_m, s.com_m, s.inertia_kgm2)).collect();
        Self::new(&v, gravity_mps2)
    }

    /// `M(phi)`: `C_jk cos(phi_j - phi_k) + delta_jk J_j`.
    #[inline]
    pub fn mass_matrix(&self, phi: &SVector<f64, N>) -> SMatrix<f64, N, N> {
        let mut m = SMatrix::<f64, N, N>::zeros();
        for j in 0..N {
            m[(j, j)] = self.c[(j, j)] + self.j[j];
            for k in (j + 1)..N {
                let v = self.c[(j, k)] * (phi[j] - phi[k]).cos();
                m[(j, k)] = v;
                m[(k, j)] = v;
            }
        }
        m
    }

    /// `M` from the sines and cosines of the angles: `cos(phi_j - phi_k) = c_j c_k + s_j s_k`
    /// (one `sin_cos` per angle instead of one `cos` per pair).
    #[inline]
    pub fn mass_matrix_sc(&self, sin: &SVector<f64, N>, cos: &SVector<f64, N>) -> SMatrix<f64, N, N> {
        let mut m = SMatrix::<f64, N, N>::zeros();
        for j in 0..N {
            m[(j, j)] = self.c[(j, j)] + self.j[j];
            for k in (j + 1)..N {
                let v = self.c[(j, k)] * (cos[j] * cos[k] + sin[j] * sin[k]);
                m[(j, k)] = v;
                m[(k, j)] = v;
            }
        }
        m
    }

    /// `b(phi, phi')_j = sum_k C_jk sin(phi_j - phi_k) phi'_k^2`.
    #[inline]
    pub fn bias(&self, phi: &SVector<f64, N>, dphi: &SVector<f64, N>) -> SVector<f64, N> {
        let mut b = SVector::<f64, N>::zeros();
        for j in 0..N {
            for k in 0..N {
                if k != j {
                    b[j] += self.c[(j, k)] * (phi[j] - phi[k]).sin() * dphi[k] * dphi[k];
                }
            }
        }
        b
    }

    /// `Q_field_j = G_j (g sin phi_j - a_h cos phi_j)`.
    #[inline]
    pub fn field(&self, phi: &SVector<f64, N>, a_h_mps2: f64) -> SVector<f64, N> {
        SVector::<f64, N>::from_fn(|j, _| self.g[j] * (self.gravity_mps2 * phi[j].sin() - a_h_mps2 * phi[j].cos()))
    }

    /// Kinetic plus gravitational potential energy (no vehicle acceleration), in J.
    pub fn energy(&self, phi: &SVector<f64, N>, dphi: &SVector<f64, N>) -> f64 {
        let m = self.mass_matrix(phi);
        let t = 0.5 * dphi.dot(&(m * dphi));
        let v: f64 = (0..N).map(|j| self.g[j] * self.gravity_mps2 * phi[j].cos()).sum();
        t + v
    }
}

/// The plant side of the plant/controller interface: generalised torques in, accelerations out.
pub trait Plant<const N: usize> {
    /// `phi''` given the state, the vehicle's in-plane acceleration and the generalised control
    /// torques `E`.
    fn acceleration(&self, phi: &SVector<f64, N>, dphi: &SVector<f64, N>, a_h_mps2: f64, torque: &SVector<f64, N>) -> SVector<f64, N>;
}

impl<const N: usize> Plant<N> for Chain<N> {
    #[inline]
    fn acceleration(&self, phi: &SVector<f64, N>, dphi: &SVector<f64, N>, a_h_mps2: f64, torque: &SVector<f64, N>) -> SVector<f64, N> {
        let m = self.mass_matrix(phi);
        let rhs = self.field(phi, a_h_mps2) - self.bias(phi, dphi) + torque;
        solve_spd(m, rhs)
    }
}

/// Solve `M x = r` for a symmetric positive definite `M`: closed form for N <= 2, Gaussian
/// elimination with partial pivoting above.
#[inline]
pub fn solve_spd<const N: usize>(m: SMatrix<f64, N, N>, r: SVector<f64, N>) -> SVector<f64, N> {
    match N {
        1 => SVector::<f64, N>::from_fn(|_, _| r[0] / m[(0, 0)]),
        2 => {
            let det = m[(0, 0)] * m[(1, 1)] - m[(0, 1)] * m[(1, 0)];
            let x0 = (m[(1, 1)] * r[0] - m[(0, 1)] * r[1]) / det;
            let x1 = (m[(0, 0)] * r[1] - m[(1, 0)] * r[0]) / det;
            SVector::<f64, N>::from_fn(|i, _| if i == 0 { x0 } else { x1 })
        }
        _ => {
            // Gaussian elimination with partial pivoting (M is small and well conditioned).
            let mut a = m;
            let mut x = r;
            for col in 0..N {
                let mut piv = col;
                for row in (col + 1)..N {
                    if a[(row, col)].abs() > a[(piv, col)].abs() {
                        piv = row;
                    }
                }
                if piv != col {
                    a.swap_rows(piv, col);
                    x.swap_rows(piv, col);
                }
                let d = a[(col, col)];
                for row in (col + 1)..N {
                    let f = a[(row, col)] / d;
                    if f != 0.0 {
                        for c in col..N {
                            a[(row, c)] -= f * a[(col, c)];
                        }
                        x[row] -= f * x[col];
                    }
                }
            }
            for row in (0..N).rev() {
                let mut v = x[row];
                for c in (row + 1)..N {
                    v -= a[(row, c)] * x[c];
                }
                x[row] = v / a[(row, row)];
            }
            x
        }
    }
}
