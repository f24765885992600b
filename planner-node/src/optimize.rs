//! Trajectory optimisation (paper eq. 8): joint positions on the executor's time grid that stay near the reference through the phase waypoints, with the least squared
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
//! banded QP per joint and stretch of free samples, linear in the length of the phrase. The
//! joints of a chunk share its matrix, factored once (banded Cholesky); each first gets the
//! optimum with the equalities alone, which, inside every limit, is the constrained optimum
//! too. Otherwise a dual active-set method through the same factor makes the limits it breaks
//! active one at a time (`Qp::active_set`), and clarabel's interior-point method solves the
//! few chunks that method gives up on.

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
        self.solve_again(reference, fixed, None).map(|(q, _)| q)
    }

    /// [`Problem::solve`], taking the solution of every chunk an `earlier` solve (its result
    /// and chunks) had the same as it is: a trajectory solved again through mostly the same
    /// waypoints solves only the stretches that changed.
    pub fn solve_again(
        &self,
        reference: &[JointVector],
        fixed: &[bool],
        earlier: Option<(&[JointVector], &Chunks)>,
    ) -> Result<(Vec<JointVector>, Chunks), OptimizeError> {
        assert_eq!(reference.len(), fixed.len(), "one fixed flag per sample");
        let mut q = reference.to_vec();
        let mut solved = Chunks::default();
        // Every (chunk, joint) is a QP of its own. The joints of a chunk share its objective's
        // matrix (which samples are held decides it), factored once; the chunks are shared out
        // over the cores, and their results (and the first error, in chunk and joint order)
        // taken in order.
        let jobs = chunks(fixed);
        let results = crate::workers::map(&jobs, |chunk| {
            let fixed = &fixed[chunk.lo..=chunk.hi];
            let mut objective: Option<Objective> = None;
            (0..ARM_DOF)
                .filter_map(|j| {
                    let r: Vec<f64> = (chunk.lo..=chunk.hi).map(|k| reference[k][j]).collect();
                    let (lo, hi) = r.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
                    // A joint at rest through the chunk: the reference is optimal.
                    if hi - lo < 1e-12 {
                        return None;
                    }
                    let digest = digest(j, &r, fixed);
                    let reused = earlier.and_then(|(q, chunks)| {
                        let lo = *chunks.0.get(&digest)?;
                        Some(free_samples(fixed).map(|i| (chunk.lo + i, q[lo + i][j])).collect())
                    });
                    let x = reused.map_or_else(
                        || self.solve_chunk(j, *chunk, &r, objective.get_or_insert_with(|| self.objective(fixed))),
                        Ok,
                    );
                    Some((j, digest, x))
                })
                .collect::<Vec<_>>()
        });
        for (chunk, solutions) in jobs.iter().zip(results) {
            for (j, digest, x) in solutions {
                for (k, v) in x? {
                    q[k][j] = v;
                }
                solved.0.insert(digest, chunk.lo);
            }
        }
        Ok((q, solved))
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

    /// One joint over one chunk (`r` its reference, `objective` the chunk's): returns
    /// (sample, value) for its free samples.
    fn solve_chunk(
        &self,
        joint: usize,
        chunk: Chunk,
        r: &[f64],
        objective: &Objective,
    ) -> Result<Vec<(usize, f64)>, OptimizeError> {
        let free = || objective.free.iter().map(|i| chunk.lo + i);
        let q = self.gradient(objective, r);
        // The objective alone first: its optimum is the answer when it is within the limits.
        let x = objective.factor.as_ref().map(|l| banded_solve(l, &q.iter().map(|v| -v).collect::<Vec<_>>()));
        if let Some(x) = &x {
            let mut values = r.to_vec();
            for (&i, v) in objective.free.iter().zip(x) {
                values[i] = *v;
            }
            if self.within_limits(joint, &values) {
                return Ok(free().zip(x.iter().copied()).collect());
            }
        }
        let mut qp = Qp { n: objective.free.len(), p: objective.p.clone(), q, rows: Vec::new() };
        self.limits(&mut qp, joint, r, &objective.var);
        // The dual active-set method through the banded factor first, clarabel where it gives
        // no answer (a limit it cannot meet, or a step it cannot take).
        let by_active_set = objective.factor.as_ref().zip(x.clone()).and_then(|(l, x)| qp.active_set(l, x));
        let x = by_active_set.map_or_else(|| qp.solve(x), Ok).map_err(|status| OptimizeError::Infeasible {
            joint: joint + 1,
            sample: chunk.lo + objective.free[0],
            quantity: self.binding_quantity(joint, r),
            status,
        })?;
        Ok(free().zip(x).collect())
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

    /// A chunk's objective without its reference (`fixed` the chunk's held samples).
    fn objective(&self, fixed: &[bool]) -> Objective {
        let mut var = Vec::with_capacity(fixed.len());
        let mut free = Vec::new();
        for (i, held) in fixed.iter().enumerate() {
            var.push((!held).then(|| {
                free.push(i);
                free.len() - 1
            }));
        }
        // 1/2 x'Px with P = 2 (I + mu D2'D2) over the free samples, kept as its upper band.
        let mut p = vec![[2.0, 0.0, 0.0]; free.len()];
        let mu = self.mu();
        for k0 in 0..fixed.len().saturating_sub(2) {
            let t = window(&var, k0, &SECOND);
            for &(i, ci) in t.get() {
                for &(j, cj) in t.get().iter().filter(|(j, _)| *j >= i) {
                    p[i][j - i] += 2.0 * mu * ci * cj;
                }
            }
        }
        Objective { factor: cholesky(&p), var, free, p }
    }

    /// The linear term of a chunk's objective for one joint's reference `r`: from the
    /// deviation, and from the second differences that reach held samples.
    fn gradient(&self, objective: &Objective, r: &[f64]) -> Vec<f64> {
        let mut q: Vec<f64> = objective.free.iter().map(|&i| -2.0 * r[i]).collect();
        let mu = self.mu();
        for k0 in 0..r.len().saturating_sub(2) {
            let t = window(&objective.var, k0, &SECOND);
            if t.len > 0 && t.len < SECOND.len() {
                let c = constant(&objective.var, r, k0, &SECOND);
                for &(i, ci) in t.get() {
                    q[i] += 2.0 * mu * c * ci;
                }
            }
        }
        q
    }

    /// Weight of the squared second difference against the squared deviation.
    fn mu(&self) -> f64 {
        self.lambda * self.rate_hz.powi(4)
    }

    /// Adds one joint's position, velocity and acceleration limits to a chunk's QP.
    fn limits(&self, qp: &mut Qp, joint: usize, r: &[f64], var: &[Option<usize>]) {
        let dt = 1.0 / self.rate_hz;
        let limit = self.model.limits[joint];
        let range = limit.upper - limit.lower;
        for i in 0..qp.n {
            qp.row(Terms::one(i, 1.0), limit.upper, range);
            qp.row(Terms::one(i, -1.0), -limit.lower, range);
        }
        let mut bounded = |t: Terms, c: f64, bound: f64| {
            if t.len > 0 {
                qp.row(t, bound - c, bound);
                qp.row(t.negated(), bound + c, bound);
            }
        };
        for k0 in 0..r.len().saturating_sub(1) {
            bounded(window(var, k0, &FIRST), constant(var, r, k0, &FIRST), limit.velocity * dt);
            if k0 + 2 < r.len() {
                bounded(window(var, k0, &SECOND), constant(var, r, k0, &SECOND), self.accel_limit * dt * dt);
            }
        }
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

/// The first and second differences on the grid.
const FIRST: [f64; 2] = [-1.0, 1.0];
const SECOND: [f64; 3] = [1.0, -2.0, 1.0];

/// A difference over the samples from `k0` on: its terms in the variables.
fn window(var: &[Option<usize>], k0: usize, coefs: &[f64]) -> Terms {
    let mut terms = Terms { terms: [(0, 0.0); 3], len: 0 };
    for (d, c) in coefs.iter().enumerate() {
        if let Some(i) = var[k0 + d] {
            terms.terms[terms.len] = (i, *c);
            terms.len += 1;
        }
    }
    terms
}

/// A difference over the samples from `k0` on: its part from the held samples (value r).
fn constant(var: &[Option<usize>], r: &[f64], k0: usize, coefs: &[f64]) -> f64 {
    coefs.iter().enumerate().filter(|(d, _)| var[k0 + d].is_none()).map(|(d, c)| c * r[k0 + d]).sum()
}

/// A chunk's objective as far as it is the same for every joint: which samples are free, and
/// P with its Cholesky factor (None if it is not positive definite).
struct Objective {
    /// The variable of each of the chunk's samples (None for a held one).
    var: Vec<Option<usize>>,
    /// The chunk's samples (from its first) that are variables, in order.
    free: Vec<usize>,
    p: Vec<[f64; BAND + 1]>,
    factor: Option<Vec<[f64; BAND + 1]>>,
}

/// The chunk's free samples, counted from its first.
fn free_samples(fixed: &[bool]) -> impl Iterator<Item = usize> + '_ {
    fixed.iter().enumerate().filter(|(_, f)| !**f).map(|(i, _)| i)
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

/// The chunks of a solve, by [`digest`], with the sample each starts at.
#[derive(Default)]
pub struct Chunks(std::collections::HashMap<u128, usize>);

/// A 128-bit digest of what a chunk's solution depends on: the joint (its limits), the
/// reference and which samples are held.
fn digest(joint: usize, r: &[f64], fixed: &[bool]) -> u128 {
    let held = fixed.chunks(64).map(|f| f.iter().fold(0u64, |w, &b| (w << 1) | u64::from(b)));
    let words = [joint as u64, r.len() as u64].into_iter().chain(r.iter().map(|x| x.to_bits())).chain(held);
    let (a, b) = words.fold((0x9e37_79b9_7f4a_7c15u64, 0xc2b2_ae3d_27d4_eb4fu64), |(a, b), w| {
        (
            (a ^ w).wrapping_mul(0x0000_0100_0000_01b3).rotate_left(29),
            (b ^ w.rotate_left(17)).wrapping_mul(0xff51_afd7_ed55_8ccd).rotate_left(31),
        )
    });
    (u128::from(a) << 64) | u128::from(b)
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

/// Bandwidth of P: the second differences of the grid link a sample to the two after it.
const BAND: usize = 2;

/// A QP in clarabel's form: min 1/2 x'Px + q'x s.t. Ax <= b, with P banded.
struct Qp {
    n: usize,
    /// p[i][d] = P[i][i + d].
    p: Vec<[f64; BAND + 1]>,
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

/// Steps of the active-set method before clarabel is given the chunk.
const ACTIVE_SET_STEPS: usize = 100;

/// Rounds of adding violated limits to the working set before giving clarabel all of them.
const WORKING_SET_ROUNDS: usize = 8;

impl Qp {
    fn row(&mut self, terms: Terms, bound: f64, scale: f64) {
        self.rows.push(Row { terms, bound, scale });
    }

    /// The constrained optimum. Most limits are far from active: start from the optimum of the
    /// objective alone (`start`, exact when it meets every limit; None where P is not positive
    /// definite), then solve with the limits it comes near or breaks, adding any the solution
    /// still breaks.
    fn solve(&self, start: Option<Vec<f64>>) -> Result<Vec<f64>, String> {
        let Some(mut x) = start else {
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

    /// The constrained optimum by the dual active-set method of Goldfarb and Idnani, from `x`,
    /// the optimum of the objective alone (L the Cholesky factor of P): the most violated limit
    /// is made active, one at a time, and a limit whose multiplier would turn negative on the
    /// way is let go; every step is the exact optimum with its active limits as equalities,
    /// through L and the Cholesky factor of the active limits' Schur complement, kept as limits
    /// come and go. None where no step can meet a limit (the limits cannot all hold), where the
    /// active limits are too near dependent to factor, or where it has not finished in
    /// `ACTIVE_SET_STEPS`.
    fn active_set(&self, l: &[[f64; BAND + 1]], mut x: Vec<f64>) -> Option<Vec<f64>> {
        let mut active = Active { qp: self, rows: Vec::new(), u: Vec::new(), m: Vec::new(), l: Vec::new() };
        for _ in 0..ACTIVE_SET_STEPS {
            let worst = (0..self.rows.len())
                .filter(|r| !active.rows.contains(r))
                .map(|r| (r, self.rows[r].slack(&x) / self.rows[r].scale))
                .min_by(|a, b| a.1.total_cmp(&b.1));
            let Some((p, _)) = worst.filter(|(_, s)| *s < -TOLERANCE) else { return Some(x) };
            // The limit as n'x >= -bound, n its terms negated; m_p is P^-1 n.
            let mut n = vec![0.0; self.n];
            for &(i, c) in self.rows[p].terms() {
                n[i] -= c;
            }
            let m_p = banded_solve(l, &n);
            let mut multiplier = 0.0;
            loop {
                // The step in x that keeps the active limits and moves p's slack, and how the
                // active multipliers change along it.
                let b: Vec<f64> = active.rows.iter().map(|&i| self.normal_dot(i, &m_p)).collect();
                let r = active.solve(&b);
                let mut z = m_p.clone();
                for (m_j, r_j) in active.m.iter().zip(&r) {
                    for (zi, mi) in z.iter_mut().zip(m_j) {
                        *zi -= r_j * mi;
                    }
                }
                let along = self.normal_dot(p, &z);
                let full = if along > 1e-14 { -self.rows[p].slack(&x) / along } else { f64::INFINITY };
                let partial = (0..r.len())
                    .filter(|&k| r[k] > 0.0)
                    .map(|k| (active.u[k] / r[k], k))
                    .min_by(|a, b| a.0.total_cmp(&b.0));
                let t = partial.map_or(full, |(t, _)| t.min(full));
                if !t.is_finite() {
                    return None;
                }
                for (xi, zi) in x.iter_mut().zip(&z) {
                    *xi += t * zi;
                }
                for (u, r_j) in active.u.iter_mut().zip(&r) {
                    *u -= t * r_j;
                }
                multiplier += t;
                match partial.filter(|(tp, _)| *tp < full) {
                    Some((_, k)) => active.remove(k)?,
                    None => {
                        active.add(p, multiplier, m_p)?;
                        break;
                    }
                }
            }
        }
        None
    }

    /// n'v for the normal n of row `r` (its terms negated).
    fn normal_dot(&self, r: usize, v: &[f64]) -> f64 {
        self.rows[r].terms().iter().map(|&(i, c)| -c * v[i]).sum()
    }

    /// clarabel on the objective with the given rows.
    fn solve_with(&self, rows: &[usize]) -> Result<Vec<f64>, String> {
        let (mut pi, mut pj, mut pv) = (Vec::new(), Vec::new(), Vec::new());
        for (i, row) in self.p.iter().enumerate() {
            for (d, &v) in row.iter().enumerate().filter(|(d, v)| i + d < self.n && **v != 0.0) {
                pi.push(i);
                pj.push(i + d);
                pv.push(v);
            }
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

/// The Cholesky factor L of a banded P (P = L L', l[i][d] = L[i][i - d]); None if P is not
/// positive definite.
fn cholesky(p: &[[f64; BAND + 1]]) -> Option<Vec<[f64; BAND + 1]>> {
    const B: usize = BAND;
    let mut l = vec![[0.0; B + 1]; p.len()];
    for i in 0..p.len() {
        for j in i.saturating_sub(B)..=i {
            let mut s = p[j][i - j];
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
    Some(l)
}

/// The solution of P y = v, with L the Cholesky factor of P.
fn banded_solve(l: &[[f64; BAND + 1]], v: &[f64]) -> Vec<f64> {
    const B: usize = BAND;
    let n = l.len();
    let mut y = vec![0.0; n];
    for i in 0..n {
        let s: f64 = (i.saturating_sub(B)..i).map(|k| l[i][i - k] * y[k]).sum();
        y[i] = (v[i] - s) / l[i][0];
    }
    for i in (0..n).rev() {
        let s: f64 = (i + 1..(i + B + 1).min(n)).map(|k| l[k][k - i] * y[k]).sum();
        y[i] = (y[i] - s) / l[i][0];
    }
    y
}

/// The active limits of [`Qp::active_set`]: their rows, multipliers and P^-1 n, and the
/// Cholesky factor of S = N' P^-1 N (N their normals), row by row.
struct Active<'q> {
    qp: &'q Qp,
    rows: Vec<usize>,
    u: Vec<f64>,
    m: Vec<Vec<f64>>,
    l: Vec<Vec<f64>>,
}

impl Active<'_> {
    /// L y = b, L the factor of S.
    fn forward(&self, b: &[f64]) -> Vec<f64> {
        let mut y = vec![0.0; b.len()];
        for i in 0..b.len() {
            y[i] = (b[i] - (0..i).map(|j| self.l[i][j] * y[j]).sum::<f64>()) / self.l[i][i];
        }
        y
    }

    /// S r = b.
    fn solve(&self, b: &[f64]) -> Vec<f64> {
        let k = b.len();
        let mut y = self.forward(b);
        for i in (0..k).rev() {
            y[i] = (y[i] - (i + 1..k).map(|j| self.l[j][i] * y[j]).sum::<f64>()) / self.l[i][i];
        }
        y
    }

    /// Makes row `p` active with its multiplier; None where it depends on the active ones.
    fn add(&mut self, p: usize, u: f64, m_p: Vec<f64>) -> Option<()> {
        let s: Vec<f64> = self.rows.iter().map(|&i| self.qp.normal_dot(i, &m_p)).collect();
        let mut y = self.forward(&s);
        let s_pp = self.qp.normal_dot(p, &m_p);
        let d = s_pp - y.iter().map(|v| v * v).sum::<f64>();
        if d <= 1e-12 * s_pp.abs() {
            return None;
        }
        y.push(d.sqrt());
        self.l.push(y);
        self.rows.push(p);
        self.u.push(u);
        self.m.push(m_p);
        Some(())
    }

    /// Lets the `k`-th active row go, and factors S again; None where rounding leaves the rest
    /// too near dependent to factor (independent before, they are in exact arithmetic).
    fn remove(&mut self, k: usize) -> Option<()> {
        self.rows.remove(k);
        self.u.remove(k);
        self.m.remove(k);
        let (rows, m) = (std::mem::take(&mut self.rows), std::mem::take(&mut self.m));
        let u = std::mem::take(&mut self.u);
        self.l.clear();
        for ((p, u), m_p) in rows.into_iter().zip(u).zip(m) {
            self.add(p, u, m_p)?;
        }
        Some(())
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
    fn the_active_set_method_finds_the_optimum_clarabel_finds() {
        // Steps of every height under acceleration and velocity limits that bind, some held in
        // the middle too: both methods on the same QPs, to within clarabel's tolerance.
        let rig = Rig::default_rig().unwrap();
        let model = rig.arm_model(Side::Left).unwrap();
        let mut bound = 0;
        for k in 0..60 {
            let height = 0.05 + 0.01 * k as f64;
            let n = 30 + k % 7;
            let (r, mut fixed) = step(n, height);
            if k % 3 == 0 {
                fixed[15] = true;
            }
            // Below the min-jerk reference's peaks (5.77 h / T^2 and 1.875 h / T).
            let t = (n - 1) as f64 / 100.0;
            let mut p = problem(&model, 1e-4, (4.5 + 0.02 * k as f64) * height / (t * t));
            let mut limited = model.clone();
            limited.limits[1].velocity = (1.6 + 0.005 * k as f64) * height / t;
            p.model = &limited;
            let objective = p.objective(&fixed);
            let q = p.gradient(&objective, &r.iter().map(|s| s[1]).collect::<Vec<_>>());
            let mut qp = Qp { n: objective.free.len(), p: objective.p.clone(), q, rows: Vec::new() };
            p.limits(&mut qp, 1, &r.iter().map(|s| s[1]).collect::<Vec<_>>(), &objective.var);
            let l = objective.factor.as_ref().unwrap();
            let start = banded_solve(l, &qp.q.iter().map(|v| -v).collect::<Vec<_>>());
            let broken = qp.rows.iter().any(|row| row.slack(&start) < 0.0);
            let Ok(clarabel) = qp.solve_with(&(0..qp.rows.len()).collect::<Vec<_>>()) else { continue };
            let active = qp.active_set(l, start).expect("the limits can be met");
            // Within the limits, no worse than clarabel's, and near it (clarabel stops within
            // its own tolerance of the optimum).
            assert!(qp.rows.iter().all(|row| row.slack(&active) >= -TOLERANCE * row.scale), "step {k}: a limit broken");
            let cost = |x: &[f64]| {
                let px = |i: usize| {
                    (0..=BAND).filter(|d| i + d < qp.n).map(|d| qp.p[i][d] * x[i + d]).sum::<f64>()
                        + (1..=BAND.min(i)).map(|d| qp.p[i - d][d] * x[i - d]).sum::<f64>()
                };
                (0..qp.n).map(|i| 0.5 * x[i] * px(i) + qp.q[i] * x[i]).sum::<f64>()
            };
            assert!(cost(&active) <= cost(&clarabel) + 1e-9 * cost(&clarabel).abs(), "step {k}: a higher cost");
            let worst = active.iter().zip(&clarabel).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            assert!(worst < 1e-4, "step {k}: {worst} rad apart");
            bound += usize::from(broken);
        }
        assert!(bound > 20, "{bound} of the QPs have limits the objective alone breaks");
    }

    #[test]
    fn solving_again_takes_the_unchanged_stretches_and_solves_the_changed_one() {
        // Two steps, held apart; the second made higher.
        let rig = Rig::default_rig().unwrap();
        let model = rig.arm_model(Side::Left).unwrap();
        let p = problem(&model, 1e-4, 30.0);
        let (a, fa) = step(26, 0.3);
        let two = |height: f64| {
            let (b, fb) = step(26, height);
            let r: Vec<JointVector> = a
                .iter()
                .chain(b.iter().map(|q| [q[0], q[1] + 0.3, 0.0, 0.0, 0.0, 0.0]).collect::<Vec<_>>().iter())
                .copied()
                .collect();
            (r, [fa.clone(), fb].concat())
        };
        let (r1, f1) = two(0.2);
        let (q1, chunks) = p.solve_again(&r1, &f1, None).unwrap();
        let (r2, f2) = two(0.25);
        // Marked, so that what is taken from the earlier solution shows.
        let marked: Vec<JointVector> = q1.iter().map(|q| q.map(|x| x + 1e-3)).collect();
        let (again, _) = p.solve_again(&r2, &f2, Some((&marked, &chunks))).unwrap();
        let fresh = p.solve(&r2, &f2).unwrap();
        let free = |k: usize| !f2[k];
        assert!((0..26).filter(|&k| free(k)).all(|k| again[k][1] == marked[k][1]), "the first step taken as it was");
        assert_eq!(again[26..], fresh[26..], "the second solved again");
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
