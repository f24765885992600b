//! Independent jobs shared out over the machine's cores, their results in the jobs' order.

/// `f` of every job, the jobs split into one run of consecutive jobs per core.
pub(crate) fn map<T: Sync, R: Send>(jobs: &[T], f: impl Fn(&T) -> R + Sync) -> Vec<R> {
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get()).min(jobs.len()).max(1);
    if threads == 1 {
        return jobs.iter().map(f).collect();
    }
    let f = &f;
    std::thread::scope(|scope| {
        let handles: Vec<_> = jobs
            .chunks(jobs.len().div_ceil(threads))
            .map(|part| scope.spawn(move || part.iter().map(f).collect::<Vec<_>>()))
            .collect();
        handles.into_iter().flat_map(|h| h.join().expect("a worker does not panic")).collect()
    })
}

/// As many parts of `0..n` as there are cores, each starting at a multiple of `step`.
pub(crate) fn ranges(n: usize, step: usize) -> Vec<std::ops::Range<usize>> {
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get()).max(1);
    let per = n.div_ceil(threads).div_ceil(step).max(1) * step;
    (0..n).step_by(per).map(|start| start..(start + per).min(n)).collect()
}
