//! The dense reference of Eq. 24: the system formed afresh and solved by faer LU.

use super::super::mixture::Mixture;
use super::super::model::ClusterModel;
use faer::linalg::solvers::Solve;
use faer::{Accum, Mat, Par};

/// The dense system `A = ΦᵀHΦ + βI`, `b = ΦᵀR̄` built afresh from the clusters and the model.
pub fn dense_system(mix: &Mixture, model: &ClusterModel, beta: f64) -> (Mat<f64>, Vec<f64>) {
    let k = mix.len();
    let phi = Mat::from_fn(k, k, |i, j| mix.phi_entry(i, j));
    let mut h = Mat::<f64>::zeros(k, k);
    let mut row = Vec::new();
    let mut rbar = vec![0.0; k];
    for i in 0..k {
        model.h_row(i, &mut row);
        for &(c, v) in &row {
            h[(i, c)] += v;
        }
        rbar[i] = model.rbar(i);
    }
    let mut hphi = Mat::<f64>::zeros(k, k);
    faer::linalg::matmul::matmul(&mut hphi, Accum::Replace, &h, &phi, 1.0, Par::Seq);
    let mut a = Mat::<f64>::zeros(k, k);
    faer::linalg::matmul::matmul(
        &mut a,
        Accum::Replace,
        phi.transpose(),
        &hphi,
        1.0,
        Par::Seq,
    );
    for i in 0..k {
        a[(i, i)] += beta;
    }
    let b = (0..k)
        .map(|j| (0..k).map(|i| phi[(i, j)] * rbar[i]).sum())
        .collect();
    (a, b)
}

/// The weights of Eq. 24 by a fresh dense solve (faer LU) of [`dense_system`].
pub fn dense_reference(mix: &Mixture, model: &ClusterModel, beta: f64) -> Vec<f64> {
    let (a, b) = dense_system(mix, model, beta);
    let k = b.len();
    let mut rhs = Mat::from_fn(k, 1, |i, _| b[i]);
    a.partial_piv_lu().solve_in_place(&mut rhs);
    (0..k).map(|i| rhs[(i, 0)]).collect()
}
