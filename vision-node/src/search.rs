//! The instrument's place within the board's plane, found by fitting the model to the image:
//! across the strings and the turn by how the seven strings' lines stand out of the lacquer
//! (each string's median contrast along its line, so that an arm, a highlight or a crossing
//! crack over part of a string does not move it), then along the strings by the thirteen hui.
//! Both are grid searches over the rig's placement bounds, then finer ones around the best.

use guqin_core::instrument::HUI_COUNT;
use nalgebra::Isometry3;

use crate::VisionError;
use crate::model::{Evidence, HUI, STRINGS, View, in_plane, median};

/// Points sampled along each string's sounding length.
const SAMPLES: usize = 64;
/// A line's contrast is taken against the ridge this many pixels either side.
const SIDE_PX: f64 = 3.0;
/// Fewer usable samples than this and a line says nothing.
const MIN_SAMPLES: usize = 8;
/// The weakest of the seven strings must stand out at least this many times more than what is
/// found one spacing beyond the outer strings, where that is string-like, or the pattern may
/// sit one string over.
const MIN_MARGIN: f32 = 2.0;
/// What lies beyond the outer strings counts as string-like above this share of a typical
/// string's contrast.
const BEYOND_SHARE: f32 = 0.25;

/// Each string's median contrast along the line where `pose` puts it (string 0-based; -1 and
/// 7 are the places one spacing beyond the outer strings); none where too little is usable.
fn line_contrast(view: &View, ev: &Evidence, pose: &Isometry3<f64>, i: i32) -> Option<f32> {
    let (a, b) = (view.project(&(pose * view.string_at(i, 0.0)))?, view.project(&(pose * view.string_at(i, 1.0)))?);
    let len = (b.0 - a.0).hypot(b.1 - a.1);
    let across = (-(b.1 - a.1) / len, (b.0 - a.0) / len);
    let mut values: Vec<f32> = (0..SAMPLES)
        .filter_map(|k| {
            let t = 0.02 + 0.96 * k as f64 / (SAMPLES - 1) as f64;
            let (u, v) = view.project(&(pose * view.string_at(i, t)))?;
            ev.line_contrast(u, v, across, SIDE_PX)
        })
        .collect();
    if values.len() < MIN_SAMPLES {
        return None;
    }
    median(&mut values)
}

/// How well the seven strings fit at `pose`: the sum of their median contrasts.
fn strings_score(view: &View, ev: &Evidence, pose: &Isometry3<f64>) -> f32 {
    (0..STRINGS).map(|i| line_contrast(view, ev, pose, i).unwrap_or(0.0)).sum()
}

/// The best of a grid of in-plane moves `(dx, dy, yaw)` of `pose` by `score`.
fn best_of(
    grid: impl Iterator<Item = (f64, f64, f64)>,
    pose: &Isometry3<f64>,
    view: &View,
    score: impl Fn(&Isometry3<f64>) -> f32,
) -> (Isometry3<f64>, f32) {
    grid.map(|(dx, dy, yaw)| {
        let p = in_plane(pose, view.model, dx, dy, yaw);
        let s = score(&p);
        (p, s)
    })
    .fold((*pose, f32::NEG_INFINITY), |best, c| if c.1 > best.1 { c } else { best })
}

/// `n` values from `-half` to `half`.
fn steps(half: f64, n: usize) -> impl Iterator<Item = f64> + Clone {
    (0..n).map(move |k| -half + 2.0 * half * k as f64 / (n - 1) as f64)
}

/// Across the strings and the turn: a coarse grid over the placement bounds (`reach_m`,
/// `reach_rad`), then two finer ones. Refuses when the strings do not stand out of what lies one
/// spacing beyond them.
pub fn across(
    view: &View,
    ev: &Evidence,
    pose: &Isometry3<f64>,
    reach_m: f64,
    reach_rad: f64,
) -> Result<Isometry3<f64>, VisionError> {
    let score = |p: &Isometry3<f64>| strings_score(view, ev, p);
    let coarse = |n_y: usize, n_yaw: usize, y: f64, yaw: f64| {
        steps(y, n_y).flat_map(move |dy| steps(yaw, n_yaw).map(move |a| (0.0, dy, a)))
    };
    let n_y = (2.0 * reach_m / 0.001).round() as usize + 1;
    let n_yaw = (2.0 * reach_rad / 0.004).round() as usize + 1;
    let (coarse_best, _) = best_of(coarse(n_y, n_yaw, reach_m, reach_rad), pose, view, score);
    // The pattern repeats a string over (a shift by a spacing and the turn that follows the
    // spacing's taper): the coarse best and its neighbours up to two strings either way, each
    // refined, and of those the one whose strings stand out most against what lies beyond them.
    let m = view.model;
    let spacing = (m.spacing_yueshan + m.spacing_longyin) / 2.0;
    let taper = (m.spacing_longyin - m.spacing_yueshan) / m.sounding_length;
    let mut candidates = Vec::new();
    for k in -2..=2 {
        let k = f64::from(k);
        let mut best = in_plane(&coarse_best, m, 0.0, k * spacing, k * taper);
        for (y, yaw) in [(0.001, 0.004), (0.0002, 0.0008)] {
            (best, _) = best_of(coarse(11, 11, y, yaw), &best, view, score);
        }
        let inner: Vec<f32> = (0..STRINGS).map(|i| line_contrast(view, ev, &best, i).unwrap_or(0.0)).collect();
        let beyond =
            [-1, STRINGS].map(|i| line_contrast(view, ev, &best, i).unwrap_or(0.0)).into_iter().fold(0.0, f32::max);
        let weakest = inner.iter().copied().fold(f32::INFINITY, f32::min);
        let typical = median(&mut inner.clone()).unwrap_or(0.0);
        let merit = inner.iter().sum::<f32>() - STRINGS as f32 * beyond.max(0.0);
        candidates.push((merit, best, weakest, beyond, typical));
    }
    let (_, best, weakest, beyond, typical) =
        candidates.into_iter().fold((f32::NEG_INFINITY, *pose, 0.0, 0.0, 0.0), |b, c| if c.0 > b.0 { c } else { b });
    // Something like a string beyond the outer ones, and a string that stands out less than
    // it: the pattern may sit a string over. (A string missing with nothing beyond is left to
    // the refinement, which names it.)
    if typical <= 0.0 || (beyond > BEYOND_SHARE * typical && weakest < MIN_MARGIN * beyond) {
        return Err(VisionError::Ambiguous { weakest, beyond });
    }
    Ok(best)
}

/// Along the strings: the thirteen hui's spot values where `pose` moved by `dx` puts them, over
/// the placement bound, then finer; also how many hui stood above `threshold` there.
pub fn along(
    view: &View,
    ev: &Evidence,
    pose: &Isometry3<f64>,
    reach_m: f64,
    threshold: f32,
) -> (Isometry3<f64>, usize) {
    let score = |p: &Isometry3<f64>| {
        (0..HUI)
            .filter_map(|k| {
                let (u, v) = view.project(&(p * view.hui(k)))?;
                ev.sample(&ev.spot, u, v)
            })
            .map(|s| s.min(4.0 * threshold))
            .sum::<f32>()
    };
    let n = (2.0 * reach_m / 0.0005).round() as usize + 1;
    let (mut best, _) = best_of(steps(reach_m, n).map(|dx| (dx, 0.0, 0.0)), pose, view, score);
    (best, _) = best_of(steps(0.0005, 11).map(|dx| (dx, 0.0, 0.0)), &best, view, score);
    let lit = (0..HUI_COUNT)
        .filter(|k| {
            view.project(&(best * view.hui(*k)))
                .and_then(|(u, v)| ev.sample(&ev.spot, u, v))
                .is_some_and(|s| s > threshold)
        })
        .count();
    (best, lit)
}
