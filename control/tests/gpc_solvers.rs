//! The structured (square-root Riccati) GPC solver returns the same first move and criterion
//! value as the paper's dense QR form.

use nalgebra::Vector3;
use quartet_control::gpc::dense::DenseSolver;
use quartet_control::gpc::model::{discretise, state, Weights};
use quartet_control::gpc::riccati::RiccatiSolver;
use quartet_model::kinematics::Pose;
use quartet_model::rng::SplitMix64;
use quartet_model::trajectory::Trajectory;
use quartet_model::{Description, Robot};

#[test]
fn structured_and_dense_agree_on_random_states() {
    let robot = Robot::nominal(&Description::default_robot());
    let tr = Trajectory::fig7();
    let mut rng = SplitMix64::new(99);
    let mut worst: f64 = 0.0;
    let mut cases = 0;
    for n in [5usize, 20, 40] {
        let mut dense = DenseSolver::new(n);
        for _ in 0..25 {
            let t = rng.uniform() * 5.0;
            let x = tr.sample(t).x
                + Vector3::new(
                    rng.normal() * 2e-3,
                    rng.normal() * 2e-3,
                    rng.normal() * 0.02,
                );
            let v = Vector3::new(rng.normal() * 0.1, rng.normal() * 0.1, rng.normal() * 0.5);
            let m = discretise(&robot, &x, &v, 1e-3).unwrap();
            let x0 = state(&x, &v);
            let mut w = vec![Pose::zeros(); n];
            tr.preview(t, 1e-3, &mut w);
            let h_prev = Vector3::new(rng.normal(), rng.normal(), rng.normal() * 0.05);
            for (h, lambda) in [(None, 3e-5), (Some(&h_prev), 3e-6)] {
                let wt = Weights::new(lambda, 0.05);
                let (ud, cd) = dense.solve(&m, &x0, &w, h, &wt).unwrap();
                let (us, cs) = RiccatiSolver.solve(&m, &x0, &w, h, &wt).unwrap();
                let rel = (ud - us).norm() / ud.norm().max(1e-300);
                assert!(
                    rel <= 1e-9,
                    "N = {n}, incremental = {}: first moves {ud:?} vs {us:?} (relative {rel:e})",
                    h.is_some()
                );
                assert!(
                    (cd - cs).abs() <= 1e-9 * cd.max(1e-30),
                    "criterion {cd:e} vs {cs:e}"
                );
                assert!(ud.norm() > 0.0);
                worst = worst.max(rel);
                cases += 1;
            }
        }
    }
    eprintln!("{cases} cases, worst relative difference of the first move {worst:e}");
}
