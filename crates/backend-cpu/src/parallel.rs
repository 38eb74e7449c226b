//! How the cpu device spreads one dispatch over the host's cores (rayon's
//! global pool, one thread per core unless `RAYON_NUM_THREADS` says
//! otherwise).
//!
//! A dispatch's items (points, rays, rows, parameters) are cut into chunks
//! of a fixed number of items, never into one piece per thread, so what is
//! computed, and in which order, does not depend on the number of threads:
//! - items with results of their own (an encoding per point, an output row
//!   per MLP row, a colour per ray) get exactly the sequential oracle's
//!   values, whatever the chunking;
//! - where items add into one sum (an MLP's weight gradient over its rows),
//!   each chunk sums its items in order and the chunk sums are added in
//!   chunk order on one thread ([`sum_in_order`]): the same bits on 1 or 64
//!   threads.
//!
//! Errors keep the sequential meaning too: every chunk's result is kept in
//! order and the first error in item order is the one reported
//! ([`first_error`]).

use std::ops::Range;

use rayon::prelude::*;

/// Items per task for kernels with much work per item (an MLP row, a ray's
/// march or compositing, a point through 16 grid levels): a task then costs
/// far more than rayon's scheduling (about a microsecond), and a batch of a
/// few thousand items still makes dozens of tasks for the cores to share.
pub(crate) const ROWS_PER_TASK: usize = 64;

/// Items per task for element-wise kernels with little work per item (an
/// Adam step per parameter).
pub(crate) const ELEMENTS_PER_TASK: usize = 16 * 1024;

/// `0..n` cut into consecutive ranges of `chunk` items (the last shorter).
pub(crate) fn ranges(n: usize, chunk: usize) -> Vec<Range<usize>> {
    let chunk = chunk.max(1);
    (0..n.div_ceil(chunk)).map(|c| c * chunk..((c + 1) * chunk).min(n)).collect()
}

/// `f` of each chunk of `0..n` (`chunk` items each), computed in parallel,
/// returned in chunk order.
pub(crate) fn map_chunks<R: Send>(n: usize, chunk: usize, f: impl Fn(Range<usize>) -> R + Sync + Send) -> Vec<R> {
    ranges(n, chunk).into_par_iter().map(f).collect()
}

/// `f` of each item `0..n`, computed in parallel (`chunk` items per task),
/// returned in item order.
pub(crate) fn map_items<R: Send>(n: usize, chunk: usize, f: impl Fn(usize) -> R + Sync + Send) -> Vec<R> {
    (0..n).into_par_iter().with_min_len(chunk.max(1)).map(f).collect()
}

/// The results in order, or the first error in order (what a sequential
/// loop stopping at the first failure reports).
pub(crate) fn first_error<T, E>(results: Vec<Result<T, E>>) -> Result<Vec<T>, E> {
    results.into_iter().collect()
}

/// The element-wise sum of `parts`, each `len` long, added in the order
/// given (from 0.0, one part after another) on the calling thread.
pub(crate) fn sum_in_order<'p>(parts: impl IntoIterator<Item = &'p [f64]>, len: usize) -> Vec<f64> {
    let mut total = vec![0.0; len];
    for part in parts {
        for (t, v) in total.iter_mut().zip(part) {
            *t += v;
        }
    }
    total
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chunks_cover_every_item_once_in_order() {
        assert_eq!(ranges(0, 4), Vec::<Range<usize>>::new());
        assert_eq!(ranges(9, 4), vec![0..4, 4..8, 8..9]);
        assert_eq!(map_chunks(9, 4, |r| r.len()), vec![4, 4, 1]);
        assert_eq!(map_items(5, 2, |i| i * i), vec![0, 1, 4, 9, 16]);
    }

    #[test]
    fn the_chunked_sum_does_not_depend_on_the_number_of_threads() {
        // Values whose f64 sum depends on the order of the additions.
        let values: Vec<f64> = (0..10_000).map(|i| 1.0 / f64::from(i + 1) * if i % 3 == 0 { -1e8 } else { 1.0 }).collect();
        let sum_with = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().map_err(|e| e.to_string())?;
            Ok::<_, String>(pool.install(|| {
                let parts = map_chunks(values.len(), ROWS_PER_TASK, |r| vec![values[r].iter().sum::<f64>()]);
                sum_in_order(parts.iter().map(Vec::as_slice), 1)[0]
            }))
        };
        let one = sum_with(1).unwrap();
        for threads in [2, 3, 8] {
            assert_eq!(sum_with(threads).unwrap().to_bits(), one.to_bits(), "{threads} threads");
        }
    }

    #[test]
    fn the_first_error_in_order_is_reported() {
        let results: Vec<Result<usize, usize>> = map_items(100, 3, |i| if i % 40 == 39 { Err(i) } else { Ok(i) });
        assert_eq!(first_error(results), Err(39));
    }
}
