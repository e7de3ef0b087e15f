//! Small dense kernels of the evaluation: a small inverse (Gauss–Jordan) and the
//! multiply-add kernels, portable and AVX2 + FMA (chosen at run time).

/// Inverts a small m×m matrix by Gauss–Jordan with partial pivoting; false if singular.
pub(super) fn invert_small(a: &mut [f64], inv: &mut [f64], m: usize) -> bool {
    let amax = a.iter().fold(0.0f64, |acc, x| acc.max(x.abs()));
    if !(amax.is_finite() && amax > 0.0) {
        return false;
    }
    for i in 0..m {
        for j in 0..m {
            inv[i * m + j] = if i == j { 1.0 } else { 0.0 };
        }
    }
    for col in 0..m {
        let mut piv = col;
        for r in col + 1..m {
            if a[r * m + col].abs() > a[piv * m + col].abs() {
                piv = r;
            }
        }
        let p = a[piv * m + col];
        if !(p.abs() > 1e-13 * amax) {
            return false;
        }
        if piv != col {
            for j in 0..m {
                a.swap(piv * m + j, col * m + j);
                inv.swap(piv * m + j, col * m + j);
            }
        }
        let ip = 1.0 / p;
        for j in 0..m {
            a[col * m + j] *= ip;
            inv[col * m + j] *= ip;
        }
        for r in 0..m {
            if r != col {
                let f = a[r * m + col];
                if f != 0.0 {
                    for j in 0..m {
                        a[r * m + j] -= f * a[col * m + j];
                        inv[r * m + j] -= f * inv[col * m + j];
                    }
                }
            }
        }
    }
    true
}

/// The vector kernels, in two instantiations: portable scalar loops, and AVX2 +
/// FMA intrinsics (chosen at run time; the callers are compiled with the features).
pub(crate) trait Madd {
    fn dot(a: &[f64], b: &[f64]) -> f64;
    fn axpy(alpha: f64, x: &[f64], y: &mut [f64]);
    /// The dot products of `R` rows with `V` vectors (all of one length), so that
    /// each loaded chunk serves several multiply-adds.
    #[inline(always)]
    fn dot_block<const R: usize, const V: usize>(
        rows: [&[f64]; R],
        vs: [&[f64]; V],
    ) -> [[f64; V]; R] {
        let mut out = [[0.0; V]; R];
        for r in 0..R {
            for v in 0..V {
                out[r][v] = Self::dot(rows[r], vs[v]);
            }
        }
        out
    }
    /// `outs[v] += Σ_r coef[v][r] · rows[r]` (all of one length).
    #[inline(always)]
    fn axpy_block<const R: usize, const V: usize>(
        rows: [&[f64]; R],
        coef: [[f64; R]; V],
        outs: [&mut [f64]; V],
    ) {
        for (v, out) in outs.into_iter().enumerate() {
            for r in 0..R {
                Self::axpy(coef[v][r], rows[r], out);
            }
        }
    }
    /// `row −= Σ_l coef_l ys[l·stride ..]`.
    #[inline(always)]
    fn sub_combination(row: &mut [f64], coef: &[f64], ys: &[f64], stride: usize) {
        let k = row.len();
        for (l, &c) in coef.iter().enumerate() {
            if c != 0.0 {
                Self::axpy(-c, &ys[l * stride..l * stride + k], row);
            }
        }
    }
}
pub(crate) struct Plain;
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
pub(crate) struct Fused;
impl Madd for Plain {
    #[inline(always)]
    fn dot(a: &[f64], b: &[f64]) -> f64 {
        let n = a.len().min(b.len());
        let (a, b) = (&a[..n], &b[..n]);
        let mut acc = [0.0f64; 4];
        let ca = a.chunks_exact(4);
        let cb = b.chunks_exact(4);
        let (ra, rb) = (ca.remainder(), cb.remainder());
        for (x, y) in ca.zip(cb) {
            for l in 0..4 {
                acc[l] += x[l] * y[l];
            }
        }
        let mut s = (acc[0] + acc[2]) + (acc[1] + acc[3]);
        for (x, y) in ra.iter().zip(rb) {
            s += x * y;
        }
        s
    }
    #[inline(always)]
    fn axpy(alpha: f64, x: &[f64], y: &mut [f64]) {
        for (yi, xi) in y.iter_mut().zip(x) {
            *yi += alpha * xi;
        }
    }
}
#[cfg(target_arch = "x86_64")]
impl Madd for Fused {
    #[inline(always)]
    fn dot(a: &[f64], b: &[f64]) -> f64 {
        // SAFETY: only reached from functions compiled with AVX2 + FMA, which
        // are called only after run-time detection.
        unsafe { simd::dot(a, b) }
    }
    #[inline(always)]
    fn axpy(alpha: f64, x: &[f64], y: &mut [f64]) {
        // SAFETY: as above.
        unsafe { simd::axpy(alpha, x, y) }
    }
    #[inline(always)]
    fn sub_combination(row: &mut [f64], coef: &[f64], ys: &[f64], stride: usize) {
        // SAFETY: as above.
        unsafe { simd::sub_combination(row, coef, ys, stride) }
    }
    #[inline(always)]
    fn dot_block<const R: usize, const V: usize>(
        rows: [&[f64]; R],
        vs: [&[f64]; V],
    ) -> [[f64; V]; R] {
        // SAFETY: as above.
        unsafe { simd::dot_block(rows, vs) }
    }
    #[inline(always)]
    fn axpy_block<const R: usize, const V: usize>(
        rows: [&[f64]; R],
        coef: [[f64; R]; V],
        outs: [&mut [f64]; V],
    ) {
        // SAFETY: as above.
        unsafe { simd::axpy_block(rows, coef, outs) }
    }
}

#[cfg(target_arch = "x86_64")]
mod simd {
    use std::arch::x86_64::*;

    #[target_feature(enable = "avx2,fma")]
    #[inline]
    pub(super) unsafe fn dot(a: &[f64], b: &[f64]) -> f64 {
        let n = a.len().min(b.len());
        let (pa, pb) = (a.as_ptr(), b.as_ptr());
        let mut acc0 = _mm256_setzero_pd();
        let mut acc1 = _mm256_setzero_pd();
        let mut acc2 = _mm256_setzero_pd();
        let mut acc3 = _mm256_setzero_pd();
        let mut i = 0;
        while i + 16 <= n {
            acc0 = _mm256_fmadd_pd(_mm256_loadu_pd(pa.add(i)), _mm256_loadu_pd(pb.add(i)), acc0);
            acc1 = _mm256_fmadd_pd(
                _mm256_loadu_pd(pa.add(i + 4)),
                _mm256_loadu_pd(pb.add(i + 4)),
                acc1,
            );
            acc2 = _mm256_fmadd_pd(
                _mm256_loadu_pd(pa.add(i + 8)),
                _mm256_loadu_pd(pb.add(i + 8)),
                acc2,
            );
            acc3 = _mm256_fmadd_pd(
                _mm256_loadu_pd(pa.add(i + 12)),
                _mm256_loadu_pd(pb.add(i + 12)),
                acc3,
            );
            i += 16;
        }
        while i + 4 <= n {
            acc0 = _mm256_fmadd_pd(_mm256_loadu_pd(pa.add(i)), _mm256_loadu_pd(pb.add(i)), acc0);
            i += 4;
        }
        let acc = _mm256_add_pd(_mm256_add_pd(acc0, acc1), _mm256_add_pd(acc2, acc3));
        let mut lanes = [0.0f64; 4];
        _mm256_storeu_pd(lanes.as_mut_ptr(), acc);
        let mut s = (lanes[0] + lanes[2]) + (lanes[1] + lanes[3]);
        while i < n {
            s = (*pa.add(i)).mul_add(*pb.add(i), s);
            i += 1;
        }
        s
    }

    #[target_feature(enable = "avx2,fma")]
    #[inline]
    pub(super) unsafe fn dot_block<const R: usize, const V: usize>(
        rows: [&[f64]; R],
        vs: [&[f64]; V],
    ) -> [[f64; V]; R] {
        let mut n = usize::MAX;
        for r in rows.iter() {
            n = n.min(r.len());
        }
        for v in vs.iter() {
            n = n.min(v.len());
        }
        if R == 0 || V == 0 {
            return [[0.0; V]; R];
        }
        let pr = rows.map(|r| r.as_ptr());
        let pv = vs.map(|v| v.as_ptr());
        let mut acc = [[_mm256_setzero_pd(); V]; R];
        let mut i = 0;
        while i + 4 <= n {
            let x = pv.map(|p| _mm256_loadu_pd(p.add(i)));
            for r in 0..R {
                let a = _mm256_loadu_pd(pr[r].add(i));
                for v in 0..V {
                    acc[r][v] = _mm256_fmadd_pd(a, x[v], acc[r][v]);
                }
            }
            i += 4;
        }
        let mut out = [[0.0f64; V]; R];
        for r in 0..R {
            for v in 0..V {
                let mut lanes = [0.0f64; 4];
                _mm256_storeu_pd(lanes.as_mut_ptr(), acc[r][v]);
                let mut t = (lanes[0] + lanes[2]) + (lanes[1] + lanes[3]);
                for j in i..n {
                    t = (*pr[r].add(j)).mul_add(*pv[v].add(j), t);
                }
                out[r][v] = t;
            }
        }
        out
    }

    #[target_feature(enable = "avx2,fma")]
    #[inline]
    pub(super) unsafe fn axpy_block<const R: usize, const V: usize>(
        rows: [&[f64]; R],
        coef: [[f64; R]; V],
        outs: [&mut [f64]; V],
    ) {
        let mut n = usize::MAX;
        for r in rows.iter() {
            n = n.min(r.len());
        }
        for o in outs.iter() {
            n = n.min(o.len());
        }
        if R == 0 || V == 0 {
            return;
        }
        let pr = rows.map(|r| r.as_ptr());
        let po = outs.map(|o| o.as_mut_ptr());
        let c = coef.map(|cv| cv.map(|x| _mm256_set1_pd(x)));
        let mut i = 0;
        while i + 4 <= n {
            let a = pr.map(|p| _mm256_loadu_pd(p.add(i)));
            for v in 0..V {
                let mut y = _mm256_loadu_pd(po[v].add(i));
                for r in 0..R {
                    y = _mm256_fmadd_pd(c[v][r], a[r], y);
                }
                _mm256_storeu_pd(po[v].add(i), y);
            }
            i += 4;
        }
        while i < n {
            for v in 0..V {
                let mut y = *po[v].add(i);
                for r in 0..R {
                    y = coef[v][r].mul_add(*pr[r].add(i), y);
                }
                *po[v].add(i) = y;
            }
            i += 1;
        }
    }

    #[target_feature(enable = "avx2,fma")]
    #[inline]
    pub(super) unsafe fn sub_combination(row: &mut [f64], coef: &[f64], ys: &[f64], stride: usize) {
        let n = row.len();
        let m = coef.len();
        assert!(m == 0 || ys.len() >= (m - 1) * stride + n);
        let pr = row.as_mut_ptr();
        let py = ys.as_ptr();
        let mut i = 0;
        while i + 8 <= n {
            let mut acc0 = _mm256_loadu_pd(pr.add(i));
            let mut acc1 = _mm256_loadu_pd(pr.add(i + 4));
            for l in 0..m {
                let c = _mm256_set1_pd(coef[l]);
                acc0 = _mm256_fnmadd_pd(c, _mm256_loadu_pd(py.add(l * stride + i)), acc0);
                acc1 = _mm256_fnmadd_pd(c, _mm256_loadu_pd(py.add(l * stride + i + 4)), acc1);
            }
            _mm256_storeu_pd(pr.add(i), acc0);
            _mm256_storeu_pd(pr.add(i + 4), acc1);
            i += 8;
        }
        while i < n {
            let mut t = *pr.add(i);
            for l in 0..m {
                t = (-coef[l]).mul_add(*py.add(l * stride + i), t);
            }
            *pr.add(i) = t;
            i += 1;
        }
    }

    #[target_feature(enable = "avx2,fma")]
    #[inline]
    pub(super) unsafe fn axpy(alpha: f64, x: &[f64], y: &mut [f64]) {
        let n = x.len().min(y.len());
        let (px, py) = (x.as_ptr(), y.as_mut_ptr());
        let va = _mm256_set1_pd(alpha);
        let mut i = 0;
        while i + 8 <= n {
            let y0 = _mm256_fmadd_pd(va, _mm256_loadu_pd(px.add(i)), _mm256_loadu_pd(py.add(i)));
            let y1 = _mm256_fmadd_pd(
                va,
                _mm256_loadu_pd(px.add(i + 4)),
                _mm256_loadu_pd(py.add(i + 4)),
            );
            _mm256_storeu_pd(py.add(i), y0);
            _mm256_storeu_pd(py.add(i + 4), y1);
            i += 8;
        }
        while i < n {
            *py.add(i) = alpha.mul_add(*px.add(i), *py.add(i));
            i += 1;
        }
    }
}

/// Proof that this CPU has AVX2 and FMA: its field is private to this module,
/// so the only way to get one is [`simd_available`]'s run-time detection. The
/// fused kernels are entered only through a match on it, which is what makes
/// their `unsafe` calls sound.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
pub(super) struct Avx2Fma {
    _detected: (),
}

/// The kernels in use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
pub(super) enum Simd {
    /// The portable scalar loops.
    None,
    /// AVX2 + FMA, with the proof of detection.
    Avx2(Avx2Fma),
}

pub(super) fn simd_available() -> Simd {
    // EMRL_NO_SIMD forces the portable kernels (for testing them).
    if std::env::var_os("EMRL_NO_SIMD").is_some() {
        return Simd::None;
    }
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            return Simd::Avx2(Avx2Fma { _detected: () });
        }
        Simd::None
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        Simd::None
    }
}

#[inline(always)]
pub(crate) fn dot<M: Madd>(a: &[f64], b: &[f64]) -> f64 {
    M::dot(a, b)
}

/// `y += alpha x`.
#[inline(always)]
pub(crate) fn axpy<M: Madd>(alpha: f64, x: &[f64], y: &mut [f64]) {
    if alpha == 0.0 {
        return;
    }
    M::axpy(alpha, x, y)
}

/// `out(i, j, a_i · b_j)` for all `i < na`, `j < nb`, in register blocks of
/// 4 rows × 3 vectors (every loaded chunk serves several multiply-adds).
#[inline(always)]
pub(super) fn cross<'a, M: Madd>(
    na: usize,
    a: impl Fn(usize) -> &'a [f64],
    nb: usize,
    b: impl Fn(usize) -> &'a [f64],
    mut out: impl FnMut(usize, usize, f64),
) {
    let mut i = 0;
    while i + 4 <= na {
        cross_rows::<M, 4>([a(i), a(i + 1), a(i + 2), a(i + 3)], i, nb, &b, &mut out);
        i += 4;
    }
    while i < na {
        cross_rows::<M, 1>([a(i)], i, nb, &b, &mut out);
        i += 1;
    }
}

#[inline(always)]
pub(super) fn cross_rows<'a, M: Madd, const R: usize>(
    rows: [&[f64]; R],
    i0: usize,
    nb: usize,
    b: &impl Fn(usize) -> &'a [f64],
    out: &mut impl FnMut(usize, usize, f64),
) {
    let mut j = 0;
    while j + 3 <= nb {
        let d = M::dot_block(rows, [b(j), b(j + 1), b(j + 2)]);
        for (r, dr) in d.iter().enumerate() {
            for (v, &x) in dr.iter().enumerate() {
                out(i0 + r, j + v, x);
            }
        }
        j += 3;
    }
    if nb - j == 2 {
        let d = M::dot_block(rows, [b(j), b(j + 1)]);
        for (r, dr) in d.iter().enumerate() {
            out(i0 + r, j, dr[0]);
            out(i0 + r, j + 1, dr[1]);
        }
    } else if nb - j == 1 {
        let d = M::dot_block(rows, [b(j)]);
        for (r, dr) in d.iter().enumerate() {
            out(i0 + r, j, dr[0]);
        }
    }
}

/// `outs[v] += Σ_i coef(i)[v] · a_i` over `i < na`, four rows at a time (one
/// load and store of each output chunk per four rows).
#[inline(always)]
pub(super) fn rows_axpy<'a, M: Madd, const V: usize>(
    na: usize,
    a: impl Fn(usize) -> &'a [f64],
    coef: impl Fn(usize) -> [f64; V],
    mut outs: [&mut [f64]; V],
) {
    let mut i = 0;
    while i + 4 <= na {
        let c = [coef(i), coef(i + 1), coef(i + 2), coef(i + 3)];
        if c.iter().any(|cv| cv.iter().any(|&x| x != 0.0)) {
            let ct: [[f64; 4]; V] = std::array::from_fn(|v| [c[0][v], c[1][v], c[2][v], c[3][v]]);
            M::axpy_block(
                [a(i), a(i + 1), a(i + 2), a(i + 3)],
                ct,
                outs.each_mut().map(|o| &mut o[..]),
            );
        }
        i += 4;
    }
    while i < na {
        let c = coef(i);
        if c.iter().any(|&x| x != 0.0) {
            let ct: [[f64; 1]; V] = std::array::from_fn(|v| [c[v]]);
            M::axpy_block([a(i)], ct, outs.each_mut().map(|o| &mut o[..]));
        }
        i += 1;
    }
}
