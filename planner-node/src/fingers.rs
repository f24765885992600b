//! Working-finger assignment (paper eq. 6-7), solved exactly by dynamic programming over the
//! feasible fingers of each event's string.

use guqin_core::rig::{HandModel, PlannerWeights};
use guqin_core::score::{Event, Finger};

use crate::PlanError;

/// The paper's C_ref + C_tr for a whole assignment.
pub fn cost(events: &[Event], fingers: &[Finger], w: &PlannerWeights) -> f64 {
    let c_ref: f64 = events.iter().zip(fingers).map(|(e, f)| if *f != e.finger { w.w_r } else { 0.0 }).sum();
    let c_tr: f64 = events
        .windows(2)
        .zip(fingers.windows(2))
        .map(|(e, f)| {
            let switch = if f[0] != f[1] { w.w_s } else { 0.0 };
            switch + w.w_d * f64::from(e[1].string.number().abs_diff(e[0].string.number()))
        })
        .sum();
    c_ref + c_tr
}

fn feasible(hand: &HandModel, e: &Event) -> Vec<Finger> {
    hand.fingers.iter().filter(|(_, m)| m.strings.contains(&e.string.number())).map(|(f, _)| *f).collect()
}

/// The assignment minimising `cost`, ties broken towards the score's fingering.
pub fn assign(events: &[Event], hand: &HandModel, w: &PlannerWeights) -> Result<Vec<Finger>, PlanError> {
    let layers: Vec<Vec<Finger>> = events
        .iter()
        .map(|e| {
            let f = feasible(hand, e);
            if f.is_empty() { Err(PlanError::NoFinger { event: e.index, string: e.string.number() }) } else { Ok(f) }
        })
        .collect::<Result<_, _>>()?;
    if events.is_empty() {
        return Ok(Vec::new());
    }
    let c_ref = |i: usize, f: Finger| if f != events[i].finger { w.w_r } else { 0.0 };
    // best[i][k]: least cost of events 0..=i with event i on layers[i][k]; from[i][k]: argmin.
    let mut best: Vec<Vec<f64>> = vec![layers[0].iter().map(|f| c_ref(0, *f)).collect()];
    let mut from: Vec<Vec<usize>> = vec![vec![0; layers[0].len()]];
    for i in 1..events.len() {
        let jump = w.w_d * f64::from(events[i].string.number().abs_diff(events[i - 1].string.number()));
        let (mut b, mut fr) = (Vec::new(), Vec::new());
        for f in &layers[i] {
            let (arg, c) = layers[i - 1]
                .iter()
                .enumerate()
                .map(|(k, g)| (k, best[i - 1][k] + if g != f { w.w_s } else { 0.0 }))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .expect("layers are non-empty");
            b.push(c + jump + c_ref(i, *f));
            fr.push(arg);
        }
        best.push(b);
        from.push(fr);
    }
    let last = events.len() - 1;
    let mut k = (0..layers[last].len()).min_by(|a, b| best[last][*a].total_cmp(&best[last][*b])).expect("non-empty");
    let mut out = vec![Finger::Index; events.len()];
    for i in (0..events.len()).rev() {
        out[i] = layers[i][k];
        k = from[i][k];
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use guqin_core::instrument::{Articulation, StringId};
    use guqin_core::protocol::Side;
    use guqin_core::rig::Rig;
    use guqin_core::rng::SeededRng;

    fn brute(events: &[Event], hand: &HandModel, w: &PlannerWeights) -> f64 {
        let layers: Vec<Vec<Finger>> = events.iter().map(|e| feasible(hand, e)).collect();
        let mut best = f64::INFINITY;
        let mut idx = vec![0usize; events.len()];
        loop {
            let pick: Vec<Finger> = idx.iter().zip(&layers).map(|(i, l)| l[*i]).collect();
            best = best.min(cost(events, &pick, w));
            let mut d = 0;
            loop {
                if d == idx.len() {
                    return best;
                }
                idx[d] += 1;
                if idx[d] < layers[d].len() {
                    break;
                }
                idx[d] = 0;
                d += 1;
            }
        }
    }

    #[test]
    fn dynamic_programming_matches_brute_force_on_random_phrases() {
        let rig = Rig::default_rig().unwrap();
        let hand = rig.hand(Side::Right).unwrap();
        let mut rng = SeededRng::new(11);
        for trial in 0..200 {
            let n = 1 + (rng.next_u64() % 7) as usize;
            let events: Vec<Event> = (0..n)
                .map(|i| Event {
                    index: i + 1,
                    string: StringId::new(1 + (rng.next_u64() % 7) as u8).unwrap(),
                    ioi: 0.5,
                    finger: Finger::ALL[(rng.next_u64() % 4) as usize],
                    articulation: Articulation::Open,
                    with: None,
                })
                .collect();
            let w =
                PlannerWeights { w_r: rng.uniform() * 2.0, w_s: rng.uniform(), w_d: rng.uniform() * 0.3, lambda: 0.0 };
            let got = assign(&events, hand, &w).unwrap();
            for (e, f) in events.iter().zip(&got) {
                assert!(feasible(hand, e).contains(f));
            }
            let dp = cost(&events, &got, &w);
            let bf = brute(&events, hand, &w);
            assert!((dp - bf).abs() < 1e-9, "trial {trial}: dp {dp} vs brute force {bf}");
        }
    }
}
