//! The constrained GPC's quadratic program handed to Clarabel (an interior-point solver
//! nobody here wrote): min ‖R v − c‖² subject to G v ≤ u_max, as ½ vᵀ P v + qᵀ v with
//! P = 2 RᵀR, q = −2 Rᵀc, and G v + s = u_max, s ≥ 0. Shared by the solver's cross-check
//! test (`src/gpc/constrained.rs`) and the benchmark (`benches/constrained.rs`).

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus,
};
use nalgebra::{DMatrix, DVector};

/// Solves it; `tight` asks for gaps and feasibility to 1e-12 (the cross-check) instead of
/// the defaults (the benchmark). Returns v and whether Clarabel says it solved.
pub fn solve(
    r: &DMatrix<f64>,
    c: &DVector<f64>,
    g: &DMatrix<f64>,
    u_max: f64,
    tight: bool,
) -> (Vec<f64>, bool) {
    let n = r.ncols();
    let p = 2.0 * r.transpose() * r;
    let rows: Vec<Vec<f64>> = (0..n)
        .map(|i| {
            (0..n)
                .map(|j| if i <= j { p[(i, j)] } else { 0.0 })
                .collect()
        })
        .collect();
    let pm = CscMatrix::from(rows.iter().map(|r| r.as_slice()));
    let q: Vec<f64> = (-2.0 * r.transpose() * c).iter().copied().collect();
    let grows: Vec<Vec<f64>> = (0..g.nrows())
        .map(|i| g.row(i).iter().copied().collect())
        .collect();
    let am = CscMatrix::from(grows.iter().map(|r| r.as_slice()));
    let b = vec![u_max; g.nrows()];
    let mut settings = DefaultSettingsBuilder::default();
    settings.verbose(false);
    if tight {
        settings
            .tol_gap_abs(1e-12)
            .tol_gap_rel(1e-12)
            .tol_feas(1e-12);
    }
    let cones = [NonnegativeConeT(g.nrows())];
    let mut s = DefaultSolver::new(&pm, &q, &am, &b, &cones, settings.build().unwrap()).unwrap();
    s.solve();
    let solved = matches!(
        s.solution.status,
        SolverStatus::Solved | SolverStatus::AlmostSolved
    );
    (s.solution.x.clone(), solved)
}
