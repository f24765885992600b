//! Trajectory optimisation (paper eq. 8) with clarabel: joint positions on the executor's time
//! grid that stay near the reference through the phase waypoints, with the least squared
//! acceleration, inside position, velocity and acceleration limits.
//!
//! Per joint the problem is
//!
//!   min  sum_k w (q_k - r_k)^2 + lambda * sum_k (q''_k)^2        (both terms per unit time)
//!   s.t. q_k = r_k at fixed samples (waypoints, dwells, anchors),
//!        lower <= q_k <= upper,  |q'_k| <= v_max,  |q''_k| <= a_max,
//!
//! with finite differences on the grid. Joints are independent, and two consecutive fixed
//! samples cut the grid (no difference spans them), so it is solved chunk by chunk: one small
//! banded QP per joint and stretch of free samples, linear in the length of the phrase. Each
//! chunk first gets the optimum with the equalities alone (a banded Cholesky solve); when that
//! is inside every limit no inequality is active and it is the constrained optimum too.
//! Otherwise clarabel's interior-point method solves the chunk with all its limits.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus};
use guqin_core::robot::{ARM_DOF, ArmModel, JointVector};
use thiserror::Error;

/// Constraints are met to this (rad, rad/s, rad/s^2 scaled by the grid), and checked after.
const TOLERANCE: f64 = 1e-7;

#[derive(Debug, Error, PartialEq)]
pub enum OptimizeError {
    #[error("no trajectory within the {quantity} limit of joint {joint} around sample {sample} ({status})")]
    Infeasible { joint: usize, sample: usize, quantity: Quantity, status: String },
}

use guqin_core::protocol::JointLimit;
pub use guqin_core::protocol::Quantity;

/// A waypoint's sample and its neighbours are held at rest, so a move between two waypoints has
/// two samples fewer than its span; one more for the grid's rounding of the waypoints' times.
const REST_SAMPLES: f64 = 3.0;
/// The time-optimal profile sits on its limits throughout; the optimisation also stays near its
/// min-jerk reference, and this much more time lets it.
const REST_TO_REST_MARGIN: f64 = 1.1;

/// The limits and weights of one arm's problem.
pub struct Problem<'a> {
    pub model: &'a ArmModel,
    pub accel_limit: f64,
    pub rate_hz: f64,
    /// Weight of the squared acceleration against the squared deviation, s^4.
    pub lambda: f64,
}

/// The first sample of a trajectory where a joint breaks a limit: (sample, joint, quantity,
/// value, limit), with velocity and acceleration from the grid's differences.
pub type Violation = (usize, usize, Quantity, f64, f64);

impl Problem<'_> {
    /// Optimises `reference` with the samples marked in `fixed` held where they are.
    pub fn solve(&self, reference: &[JointVector], fixed: &[bool]) -> Result<Vec<JointVector>, OptimizeError> {
        assert_eq!(reference.len(), fixed.len(), "one fixed flag per sample");
        let mut q = reference.to_vec();
        // Every (chunk, joint) is a QP of its own: they are shared out over the cores, and their
        // results (and the first error, in chunk and joint order) taken in order.
        let jobs: Vec<(Chunk, usize, Vec<f64>)> = chunks(fixed)
            .into_iter()
            .flat_map(|chunk| (0..ARM_DOF).map(move |j| (chunk, j)))
            .filter_map(|(chunk, j)| {
                let r: Vec<f64> = (chunk.lo..=chunk.hi).map(|k| reference[k][j]).collect();
                let (lo, hi) = r.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
                // A joint at rest through the chunk: the reference is optimal.
                (hi - lo >= 1e-12).then_some((chunk, j, r))
            })
            .collect();
        let solved = crate::workers::map(&jobs, |(chunk, j, r)| self.solve_chunk(*j, *chunk, r, fixed));
        for ((_, j, _), x) in jobs.iter().zip(solved) {
            for (k, v) in x? {
                q[k][*j] = v;
            }
        }
        Ok(q)
    }

    /// The first limit a trajectory breaks, if any.
    /// The velocity or acceleration excess of `q` that needs the most slowing down (velocity
    /// scales with 1/kappa, acceleration with 1/kappa^2): where a path is held as it is, the
    /// kappa it needs.
    pub fn worst_excess(&self, q: &[JointVector]) -> Option<Violation> {
        let dt = 1.0 / self.rate_hz;
        let mut worst: Option<(f64, Violation)> = None;
        for k in 1..q.len() {
            for (j, l) in self.model.limits.iter().enumerate() {
                let v = ((q[k][j] - q[k - 1][j]) / dt).abs();
                let mut found = vec![(v / l.velocity, (k, j, Quantity::Velocity, v, l.velocity))];
                if k >= 2 {
                    let a = ((q[k][j] - 2.0 * q[k - 1][j] + q[k - 2][j]) / (dt * dt)).abs();
                    found
                        .push(((a / self.accel_limit).sqrt(), (k - 1, j, Quantity::Acceleration, a, self.accel_limit)));
                }
                for (factor, v) in found {
                    if factor > 1.0 + 1e-6 && worst.as_ref().is_none_or(|w| factor > w.0) {
                        worst = Some((factor, v));
                    }
                }
            }
        }
        worst.map(|w| w.1)
    }

    pub fn violation(&self, q: &[JointVector]) -> Option<Violation> {
        let dt = 1.0 / self.rate_hz;
        for (k, s) in q.iter().enumerate() {
            for (j, l) in self.model.limits.iter().enumerate() {
                let x = s[j];
                if x < l.lower - TOLERANCE || x > l.upper + TOLERANCE {
                    return Some((k, j, Quantity::Position, x, if x < l.lower { l.lower } else { l.upper }));
                }
                if k >= 1 {
                    let v = (x - q[k - 1][j]) / dt;
                    if v.abs() > l.velocity * (1.0 + 1e-6) + TOLERANCE {
                        return Some((k, j, Quantity::Velocity, v.abs(), l.velocity));
                    }
                }
                if k >= 2 {
                    let a = (x - 2.0 * q[k - 1][j] + q[k - 2][j]) / (dt * dt);
                    if a.abs() > self.accel_limit * (1.0 + 1e-6) + TOLERANCE / (dt * dt) {
                        return Some((k - 1, j, Quantity::Acceleration, a.abs(), self.accel_limit));
                    }
                }
            }
        }
        None
    }

    /// One joint over one chunk: returns (sample, value) for its free samples.
    fn solve_chunk(
        &self,
        joint: usize,
        chunk: Chunk,
        r: &[f64],
        fixed: &[bool],
    ) -> Result<Vec<(usize, f64)>, OptimizeError> {
        // The objective alone first: its optimum is the answer when it is within the limits.
        let (qp, free) = self.build(joint, chunk, r, fixed, false);
        if let Some(x) = qp.solve_equality_only() {
            let mut values = r.to_vec();
            for (&k, v) in free.iter().zip(&x) {
                values[k - chunk.lo] = *v;
            }
            if self.within_limits(joint, &values) {
                return Ok(free.into_iter().zip(x).collect());
            }
        }
        let (qp, free) = self.build(joint, chunk, r, fixed, true);
        let x = qp.solve().map_err(|status| OptimizeError::Infeasible {
            joint: joint + 1,
            sample: free[0],
            quantity: self.binding_quantity(joint, r),
            status,
        })?;
        Ok(free.into_iter().zip(x).collect())
    }

    /// The least time a move from rest at `a` to rest at `b` takes within every joint's
    /// velocity limit and the acceleration limit (each joint bang-bang, or accelerate, coast
    /// and brake once it reaches its speed limit), plus the grid samples the optimisation holds
    /// at rest around each waypoint; and the joint limit that sets it (None for no motion).
    pub fn rest_to_rest(&self, a: &JointVector, b: &JointVector) -> (f64, Option<JointLimit>) {
        let mut slowest = (0.0, None);
        for (j, l) in self.model.limits.iter().enumerate() {
            let d = (b[j] - a[j]).abs();
            let (t, quantity) = if d * self.accel_limit <= l.velocity * l.velocity {
                (2.0 * (d / self.accel_limit).sqrt(), Quantity::Acceleration)
            } else {
                (d / l.velocity + l.velocity / self.accel_limit, Quantity::Velocity)
            };
            if d > 1e-9 && t > slowest.0 {
                slowest = (t, Some(JointLimit { joint: j as u8 + 1, quantity }));
            }
        }
        (slowest.0 * REST_TO_REST_MARGIN + REST_SAMPLES / self.rate_hz, slowest.1)
    }

    /// Whether one joint's values over a stretch of the grid meet its limits.
    fn within_limits(&self, joint: usize, values: &[f64]) -> bool {
        let dt = 1.0 / self.rate_hz;
        let l = self.model.limits[joint];
        values.iter().all(|x| *x >= l.lower && *x <= l.upper)
            && values.windows(2).all(|w| (w[1] - w[0]).abs() <= l.velocity * dt)
            && values.windows(3).all(|w| (w[2] - 2.0 * w[1] + w[0]).abs() <= self.accel_limit * dt * dt)
    }

    /// The chunk's QP: the objective, and its limits when `limits`; with the chunk samples
    /// of its variables.
    fn build(&self, joint: usize, chunk: Chunk, r: &[f64], fixed: &[bool], limits: bool) -> (Qp, Vec<usize>) {
        let dt = 1.0 / self.rate_hz;
        let limit = self.model.limits[joint];
        // Variable index of each sample of the chunk, or None for a fixed one (value r).
        let mut var = Vec::with_capacity(r.len());
        let mut free = Vec::new();
        for (k, held) in fixed.iter().enumerate().take(chunk.hi + 1).skip(chunk.lo) {
            var.push((!held).then(|| {
                free.push(k);
                free.len() - 1
            }));
        }
        let n = free.len();
        let mut qp = Qp::new(n);
        for (i, &k) in free.iter().enumerate() {
            qp.square(&[(i, 1.0)], -r[k - chunk.lo], 1.0);
            if limits {
                let range = limit.upper - limit.lower;
                qp.row(Terms::one(i, 1.0), limit.upper, range);
                qp.row(Terms::one(i, -1.0), -limit.lower, range);
            }
        }
        // A difference over a window of samples: its variable terms and its constant part.
        let window = |k0: usize, coefs: &[f64]| {
            let mut terms = [(0, 0.0); 3];
            let mut len = 0;
            let mut constant = 0.0;
            for (d, c) in coefs.iter().enumerate() {
                match var[k0 + d] {
                    Some(i) => {
                        terms[len] = (i, *c);
                        len += 1;
                    }
                    None => constant += c * r[k0 + d],
                }
            }
            (Terms { terms, len }, constant)
        };
        let mu = self.lambda / dt.powi(4);
        for k0 in 0..r.len().saturating_sub(1) {
            let (t, c) = window(k0, &[-1.0, 1.0]);
            if limits && t.len > 0 {
                let bound = limit.velocity * dt;
                qp.row(t, bound - c, bound);
                qp.row(t.negated(), bound + c, bound);
            }
            if k0 + 2 < r.len() {
                let (t, c) = window(k0, &[1.0, -2.0, 1.0]);
                if t.len > 0 {
                    qp.square(t.get(), c, mu);
                    if limits {
                        let bound = self.accel_limit * dt * dt;
                        qp.row(t, bound - c, bound);
                        qp.row(t.negated(), bound + c, bound);
                    }
                }
            }
        }
        (qp, free)
    }

    /// What most likely makes a chunk infeasible: the reference's largest ratio to a limit.
    fn binding_quantity(&self, joint: usize, r: &[f64]) -> Quantity {
        let dt = 1.0 / self.rate_hz;
        let l = self.model.limits[joint];
        let v = r.windows(2).map(|w| (w[1] - w[0]).abs() / dt).fold(0.0, f64::max) / l.velocity;
        let a =
            r.windows(3).map(|w| (w[2] - 2.0 * w[1] + w[0]).abs() / (dt * dt)).fold(0.0, f64::max) / self.accel_limit;
        if v >= a { Quantity::Velocity } else { Quantity::Acceleration }
    }
}

/// The variable terms of one difference (at most three: a second difference).
#[derive(Debug, Clone, Copy)]
struct Terms {
    terms: [(usize, f64); 3],
    len: usize,
}

impl Terms {
    fn one(i: usize, c: f64) -> Self {
        Terms { terms: [(i, c), (0, 0.0), (0, 0.0)], len: 1 }
    }

    fn get(&self) -> &[(usize, f64)] {
        &self.terms[..self.len]
    }

    fn negated(mut self) -> Self {
        for t in &mut self.terms {
            t.1 = -t.1;
        }
        self
    }
}

/// A stretch of the grid solved on its own: samples lo..=hi, every free sample of a group plus
/// the two fixed samples on each side that the differences at its edges reach.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Chunk {
    lo: usize,
    hi: usize,
}

/// Free samples grouped so that no difference links two groups: a group ends where two
/// consecutive samples are fixed.
fn chunks(fixed: &[bool]) -> Vec<Chunk> {
    let n = fixed.len();
    let mut out = Vec::new();
    let mut k = 0;
    while k < n {
        if fixed[k] {
            k += 1;
            continue;
        }
        // A free run starts at k; it goes on across single fixed samples.
        let mut last = k;
        let mut next = k + 1;
        while next < n && !(fixed[next] && (next + 1 >= n || fixed[next + 1])) {
            if !fixed[next] {
                last = next;
            }
            next += 1;
        }
        out.push(Chunk { lo: k.saturating_sub(2), hi: (last + 2).min(n - 1) });
        k = next;
    }
    out
}

/// A QP in clarabel's form: min 1/2 x'Px + q'x s.t. Ax <= b.
struct Qp {
    n: usize,
    p: Vec<(usize, usize, f64)>,
    q: Vec<f64>,
    rows: Vec<Row>,
}

/// One inequality terms . x <= bound; `scale` is the size of its limit, to judge how near it is.
struct Row {
    terms: Terms,
    bound: f64,
    scale: f64,
}

impl Row {
    fn terms(&self) -> &[(usize, f64)] {
        self.terms.get()
    }

    fn slack(&self, x: &[f64]) -> f64 {
        self.bound - self.terms().iter().map(|&(i, c)| c * x[i]).sum::<f64>()
    }
}

/// Rounds of adding violated limits to the working set before giving clarabel all of them.
const WORKING_SET_ROUNDS: usize = 8;

impl Qp {
    fn new(n: usize) -> Self {
        Qp { n, p: Vec::new(), q: vec![0.0; n], rows: Vec::new() }
    }

    /// Adds weight * (terms . x + constant)^2 to the objective.
    fn square(&mut self, terms: &[(usize, f64)], constant: f64, weight: f64) {
        for &(i, ci) in terms {
            self.q[i] += 2.0 * weight * constant * ci;
            for &(j, cj) in terms {
                if i <= j {
                    // 1/2 x'Px with P = 2 w c c', given by its upper triangle.
                    self.p.push((i, j, 2.0 * weight * ci * cj));
                }
            }
        }
    }

    fn row(&mut self, terms: Terms, bound: f64, scale: f64) {
        self.rows.push(Row { terms, bound, scale });
    }

    /// The constrained optimum. Most limits are far from active: start from the optimum of the
    /// objective alone (exact when it meets every limit), then solve with the limits it comes
    /// near or breaks, adding any the solution still breaks.
    fn solve(&self) -> Result<Vec<f64>, String> {
        let Some(mut x) = self.solve_equality_only() else {
            return self.solve_with(&(0..self.rows.len()).collect::<Vec<_>>());
        };
        let mut working: Vec<usize> = Vec::new();
        let mut in_working = vec![false; self.rows.len()];
        for _ in 0..WORKING_SET_ROUNDS {
            let near: Vec<usize> = (0..self.rows.len())
                .filter(|&r| !in_working[r] && self.rows[r].slack(&x) < 0.5 * self.rows[r].scale)
                .collect();
            let broken = near.iter().any(|&r| self.rows[r].slack(&x) < -TOLERANCE * self.rows[r].scale);
            if !broken {
                return Ok(x);
            }
            for &r in &near {
                in_working[r] = true;
            }
            working.extend(near);
            x = self.solve_with(&working)?;
        }
        self.solve_with(&(0..self.rows.len()).collect::<Vec<_>>())
    }

    /// The minimiser of the objective alone, for a P of bandwidth 2 (the second differences
    /// of the grid); None if P is not positive definite.
    fn solve_equality_only(&self) -> Option<Vec<f64>> {
        const B: usize = 2;
        let n = self.n;
        // band[i][d] = P[i][i + d]
        let mut band = vec![[0.0; B + 1]; n];
        for &(i, j, v) in &self.p {
            let d = j.checked_sub(i).filter(|d| *d <= B)?;
            band[i][d] += v;
        }
        // Cholesky P = L L', l[i][d] = L[i][i - d].
        let mut l = vec![[0.0; B + 1]; n];
        for i in 0..n {
            for j in i.saturating_sub(B)..=i {
                let mut s = band[j][i - j];
                for k in i.saturating_sub(B)..j {
                    s -= l[i][i - k] * l[j][j - k];
                }
                if i == j {
                    if s <= 0.0 {
                        return None;
                    }
                    l[i][0] = s.sqrt();
                } else {
                    l[i][i - j] = s / l[j][0];
                }
            }
        }
        let mut y = vec![0.0; n];
        for i in 0..n {
            let s: f64 = (i.saturating_sub(B)..i).map(|k| l[i][i - k] * y[k]).sum();
            y[i] = (-self.q[i] - s) / l[i][0];
        }
        for i in (0..n).rev() {
            let s: f64 = (i + 1..(i + B + 1).min(n)).map(|k| l[k][k - i] * y[k]).sum();
            y[i] = (y[i] - s) / l[i][0];
        }
        Some(y)
    }

    /// clarabel on the objective with the given rows.
    fn solve_with(&self, rows: &[usize]) -> Result<Vec<f64>, String> {
        let (mut pi, mut pj, mut pv) = (Vec::new(), Vec::new(), Vec::new());
        for &(i, j, v) in &self.p {
            pi.push(i);
            pj.push(j);
            pv.push(v);
        }
        let (mut ai, mut aj, mut av, mut b) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for (k, &r) in rows.iter().enumerate() {
            for &(i, c) in self.rows[r].terms() {
                ai.push(k);
                aj.push(i);
                av.push(c);
            }
            b.push(self.rows[r].bound);
        }
        let p = CscMatrix::new_from_triplets(self.n, self.n, pi, pj, pv);
        let a = CscMatrix::new_from_triplets(rows.len(), self.n, ai, aj, av);
        let settings = DefaultSettingsBuilder::default().verbose(false).build().map_err(|e| e.to_string())?;
        let mut solver = DefaultSolver::new(&p, &self.q, &a, &b, &[NonnegativeConeT(rows.len())], settings)
            .map_err(|e| format!("{e:?}"))?;
        solver.solve();
        match solver.solution.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => Ok(solver.solution.x.clone()),
            s => Err(format!("{s:?}")),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use guqin_core::protocol::Side;
    use guqin_core::rig::Rig;

    #[test]
    fn chunks_split_where_two_fixed_samples_meet() {
        let f = |s: &str| s.chars().map(|c| c == 'x').collect::<Vec<_>>();
        assert_eq!(chunks(&f("xx..x..xx..xx")), vec![Chunk { lo: 0, hi: 8 }, Chunk { lo: 7, hi: 12 }]);
        assert_eq!(chunks(&f("xxxx")), vec![]);
        assert_eq!(chunks(&f("x...")), vec![Chunk { lo: 0, hi: 3 }]);
    }

    fn problem(model: &ArmModel, lambda: f64, accel_limit: f64) -> Problem<'_> {
        Problem { model, accel_limit, rate_hz: 100.0, lambda }
    }

    /// A step between two rests, a quarter of a second apart.
    fn step(n: usize, height: f64) -> (Vec<JointVector>, Vec<bool>) {
        let r: Vec<JointVector> = (0..n)
            .map(|k| {
                let s = (k as f64 / (n - 1) as f64).clamp(0.0, 1.0);
                let mut q = [0.0; 6];
                q[1] = height * guqin_core::robot::min_jerk(s);
                q
            })
            .collect();
        let mut fixed = vec![false; n];
        for k in [0, 1, n - 2, n - 1] {
            fixed[k] = true;
        }
        (r, fixed)
    }

    #[test]
    fn the_optimum_keeps_fixed_samples_meets_the_limits_and_lowers_acceleration() {
        let rig = Rig::default_rig().unwrap();
        let model = rig.arm_model(Side::Left).unwrap();
        let (r, fixed) = step(26, 0.3);
        let accel =
            |q: &[JointVector]| q.windows(3).map(|w| (w[2][1] - 2.0 * w[1][1] + w[0][1]) * 1e4).collect::<Vec<_>>();
        let peak = |q: &[JointVector]| accel(q).iter().fold(0.0, |m: f64, a| m.max(a.abs()));
        let effort = |q: &[JointVector]| accel(q).iter().map(|a| a * a).sum::<f64>();
        let p = problem(&model, 1e-4, 30.0);
        let q = p.solve(&r, &fixed).unwrap();
        for (k, f) in fixed.iter().enumerate() {
            if *f {
                assert_eq!(q[k], r[k], "sample {k} is held");
            }
        }
        assert_eq!(p.violation(&q), None);
        assert!(effort(&q) < 0.99 * effort(&r), "smoother: {} vs {}", effort(&q), effort(&r));
        // A tighter limit binds: the optimum touches it and the reference broke it.
        let p = problem(&model, 0.0, 0.8 * peak(&r));
        let q = p.solve(&r, &fixed).unwrap();
        assert_eq!(p.violation(&q), None);
        assert!(peak(&q) <= 0.8 * peak(&r) * (1.0 + 1e-6));
        assert!(p.violation(&r).is_some_and(|v| v.2 == Quantity::Acceleration));
    }

    #[test]
    fn an_impossible_limit_is_an_error_naming_joint_and_quantity() {
        let rig = Rig::default_rig().unwrap();
        let model = rig.arm_model(Side::Left).unwrap();
        let (r, fixed) = step(26, 0.3);
        // 0.3 rad in 0.25 s from rest to rest needs at least 4 * 0.3 / 0.25^2 = 19 rad/s^2.
        let err = problem(&model, 1e-4, 10.0).solve(&r, &fixed).unwrap_err();
        let OptimizeError::Infeasible { joint, quantity, .. } = err;
        assert_eq!((joint, quantity), (2, Quantity::Acceleration));
    }
}
