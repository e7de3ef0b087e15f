//! Small dense LU with partial pivoting on reusable buffers (no allocation after the
//! first use at a given size), for the baselines' small systems: LSTD's `(A + δI) w = b`
//! and online LSPI's Woodbury capacitance matrix.

/// LU factors (row-major, in place) with the row permutation.
#[derive(Debug, Clone, Default)]
pub(crate) struct DenseLu {
    n: usize,
    lu: Vec<f64>,
    perm: Vec<usize>,
    tmp: Vec<f64>,
}

impl DenseLu {
    /// Factors the row-major `n × n` matrix `a`. Returns `false` if a pivot is zero or not
    /// finite (the matrix is singular to working precision); the factors are then unusable.
    pub(crate) fn factor(&mut self, a: &[f64], n: usize) -> bool {
        debug_assert_eq!(a.len(), n * n);
        self.n = n;
        self.lu.clear();
        self.lu.extend_from_slice(a);
        self.perm.clear();
        self.perm.extend(0..n);
        let lu = &mut self.lu;
        for k in 0..n {
            let mut p = k;
            let mut best = lu[k * n + k].abs();
            for i in k + 1..n {
                let v = lu[i * n + k].abs();
                if v > best {
                    best = v;
                    p = i;
                }
            }
            if !(best > 0.0 && best.is_finite()) {
                return false;
            }
            if p != k {
                for j in 0..n {
                    lu.swap(k * n + j, p * n + j);
                }
                self.perm.swap(k, p);
            }
            let pivot = lu[k * n + k];
            let (top, bottom) = lu.split_at_mut((k + 1) * n);
            let row_k = &top[k * n..k * n + n];
            for i in 0..n - k - 1 {
                let row_i = &mut bottom[i * n..i * n + n];
                let f = row_i[k] / pivot;
                row_i[k] = f;
                if f != 0.0 {
                    for j in k + 1..n {
                        row_i[j] -= f * row_k[j];
                    }
                }
            }
        }
        true
    }

    /// The smallest and largest `|u_kk|` of the last factors (a cheap conditioning
    /// indicator: their ratio is far below 1 for a nearly singular matrix).
    pub(crate) fn pivot_range(&self) -> (f64, f64) {
        let n = self.n;
        (0..n)
            .map(|k| self.lu[k * n + k].abs())
            .fold((f64::INFINITY, 0.0), |(lo, hi), v| (lo.min(v), hi.max(v)))
    }

    /// Solves `A x = b` in place with the last factors.
    pub(crate) fn solve(&mut self, b: &mut [f64]) {
        let n = self.n;
        debug_assert_eq!(b.len(), n);
        self.tmp.clear();
        self.tmp.extend(self.perm.iter().map(|&p| b[p]));
        let (lu, x) = (&self.lu, &mut self.tmp);
        for i in 0..n {
            let mut s = x[i];
            for j in 0..i {
                s -= lu[i * n + j] * x[j];
            }
            x[i] = s;
        }
        for i in (0..n).rev() {
            let mut s = x[i];
            for j in i + 1..n {
                s -= lu[i * n + j] * x[j];
            }
            x[i] = s / lu[i * n + i];
        }
        b.copy_from_slice(x);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solves_a_pivoting_system() {
        // Needs a row swap (zero leading pivot).
        let a = [0.0, 2.0, 1.0, 1.0, 1.0, 0.0, 3.0, 0.0, 1.0];
        let x_true = [1.0, -2.0, 0.5];
        let mut b = [0.0; 3];
        for i in 0..3 {
            b[i] = (0..3).map(|j| a[i * 3 + j] * x_true[j]).sum();
        }
        let mut lu = DenseLu::default();
        assert!(lu.factor(&a, 3));
        lu.solve(&mut b);
        for i in 0..3 {
            assert!((b[i] - x_true[i]).abs() < 1e-14);
        }
        assert!(!lu.factor(&[1.0, 2.0, 2.0, 4.0], 2), "singular");
    }
}
