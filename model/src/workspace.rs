//! Where the platform can stand: the poses of a grid at one orientation ψ that the closed-form
//! inverse kinematics reaches with cond(A) and the unit-consistent cond(D A) within the
//! limits the daemon's safety and `quartet check-trajectory` enforce. A trajectory outside it
//! is refused before it runs; inside it, its speeds and accelerations decide (the currents
//! and voltages `check-trajectory` reports).

use nalgebra::Vector3;

use crate::kinematics::Pose;
use crate::trajectory::check::{conditioning, Limits};
use crate::Robot;

/// A grid of poses at one ψ, each marked as within the limits or not.
#[derive(Clone, Debug, PartialEq)]
pub struct Workspace {
    /// The orientation (rad).
    pub psi: f64,
    /// Grid spacing (m).
    pub step_m: f64,
    /// The grid's first x and y (m).
    pub origin: (f64, f64),
    /// Columns (x) and rows (y).
    pub size: (usize, usize),
    /// Row by row from the smallest y: whether the pose is within the limits.
    pub ok: Vec<bool>,
}

/// The most grid points a map is made of (a finer step over a larger box is refused).
pub const MAX_POINTS: usize = 1_000_000;

/// The workspace of `robot` at orientation `psi` (rad) on a grid of `step_m` over the box the
/// base joints span, with the legs' reach around it. `None` when the step is not positive or
/// the grid would exceed [`MAX_POINTS`].
pub fn workspace(robot: &Robot, limits: &Limits, psi: f64, step_m: f64) -> Option<Workspace> {
    if !(step_m.is_finite() && step_m > 0.0) {
        return None;
    }
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for l in &robot.legs {
        (x0, x1) = (x0.min(l.base.x), x1.max(l.base.x));
        (y0, y1) = (y0.min(l.base.y), y1.max(l.base.y));
    }
    let n = |a: f64, b: f64| ((b - a) / step_m).floor() as usize + 1;
    let size = (n(x0, x1), n(y0, y1));
    if size.0.checked_mul(size.1)? > MAX_POINTS {
        return None;
    }
    let mut ok = Vec::with_capacity(size.0 * size.1);
    for j in 0..size.1 {
        for i in 0..size.0 {
            let x: Pose = Vector3::new(x0 + i as f64 * step_m, y0 + j as f64 * step_m, psi);
            ok.push(within(robot, limits, &x));
        }
    }
    Some(Workspace {
        psi,
        step_m,
        origin: (x0, y0),
        size,
        ok,
    })
}

/// Whether the platform can stand at `x`: reachable, and conditioned within `limits`.
pub fn within(robot: &Robot, limits: &Limits, x: &Pose) -> bool {
    robot
        .reduced(x, &Vector3::zeros())
        .is_ok_and(|r| conditioning(&r.input, limits).is_ok())
}

impl Workspace {
    /// The pose of grid point (i, j) (m).
    pub fn point(&self, i: usize, j: usize) -> (f64, f64) {
        (
            self.origin.0 + i as f64 * self.step_m,
            self.origin.1 + j as f64 * self.step_m,
        )
    }

    /// Grid points within the limits.
    pub fn count(&self) -> usize {
        self.ok.iter().filter(|o| **o).count()
    }

    /// The smallest box holding every point within the limits: (x min, x max, y min, y max)
    /// (m); `None` when there is none.
    pub fn extent(&self) -> Option<(f64, f64, f64, f64)> {
        let mut e: Option<(f64, f64, f64, f64)> = None;
        for j in 0..self.size.1 {
            for i in 0..self.size.0 {
                if self.ok[j * self.size.0 + i] {
                    let (x, y) = self.point(i, j);
                    let b = e.get_or_insert((x, x, y, y));
                    *b = (b.0.min(x), b.1.max(x), b.2.min(y), b.3.max(y));
                }
            }
        }
        e
    }

    /// The map as text, the largest y on top: `#` within the limits, `.` not, `o` at
    /// `mark` (a pose to show, m) when it falls on the grid.
    pub fn map(&self, mark: Option<(f64, f64)>) -> String {
        let at = mark.map(|(x, y)| {
            (
                ((x - self.origin.0) / self.step_m).round() as i64,
                ((y - self.origin.1) / self.step_m).round() as i64,
            )
        });
        let mut s = String::new();
        for j in (0..self.size.1).rev() {
            for i in 0..self.size.0 {
                s.push(if at == Some((i as i64, j as i64)) {
                    'o'
                } else if self.ok[j * self.size.0 + i] {
                    '#'
                } else {
                    '.'
                });
            }
            s.push('\n');
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Description;

    fn limits(robot: &Robot) -> Limits {
        Limits {
            current_a: 6.0,
            max_condition: 200.0,
            max_scaled_condition: 10.0,
            length_m: robot.platform_radius(),
            dt: 1e-3,
            max_duration_s: 3600.0,
            slows_where_short: false,
        }
    }

    #[test]
    fn the_centre_is_in_the_corners_are_not_and_the_map_is_symmetric() {
        let r = Robot::nominal(&Description::default_robot());
        let l = limits(&r);
        let w = workspace(&r, &l, 90f64.to_radians(), 0.01).unwrap();
        assert_eq!(w.size, (51, 51));
        // The centre of the square of base joints is within; a base joint itself is not.
        assert!(w.ok[25 * 51 + 25]);
        assert!(!w.ok[0]);
        // The default robot is symmetric about both centre lines at ψ = 90°.
        for j in 0..51 {
            for i in 0..51 {
                assert_eq!(
                    w.ok[j * 51 + i],
                    w.ok[j * 51 + (50 - i)],
                    "x mirror at ({i}, {j})"
                );
            }
        }
        let (x0, x1, y0, y1) = w.extent().unwrap();
        assert!((x0 + x1 - 0.5).abs() < 1e-9 && (y0 + y1 - 0.5).abs() < 1e-9);
        // Each point of the map agrees with the pointwise check.
        let (x, y) = w.point(40, 10);
        assert_eq!(
            w.ok[10 * 51 + 40],
            within(&r, &l, &Vector3::new(x, y, w.psi))
        );
        let map = w.map(Some((0.25, 0.25)));
        assert_eq!(map.lines().count(), 51);
        assert_eq!(map.lines().nth(25).unwrap().chars().nth(25), Some('o'));
        assert!(workspace(&r, &l, 0.0, 0.0).is_none());
        assert!(workspace(&r, &l, 0.0, 1e-5).is_none(), "beyond MAX_POINTS");
    }
}
