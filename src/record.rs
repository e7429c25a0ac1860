//! A run's recorded columns, all of them in one allocation.
//!
//! A 20 s spatial run records 45 numbers per control period, 7 MB in all.
//! As seven separate columns of up to about a megabyte, the C allocator
//! returned them to the system when the arrays were freed, and the next run
//! faulted every page in again: 1,724 page faults, about 3 ms of a 25 ms
//! run. One buffer of that size stays with the allocator between runs
//! (glibc raises its mmap threshold to the size of a mapped block freed, and
//! its trim threshold to twice that), so a process that runs many
//! simulations reuses the same pages.
//!
//! The buffer holds `B` blocks, each `rows x width` in row-major order, one
//! after another. Rows are written in place into the reserved capacity (no
//! zero-filling first, which would cost a pass over the 7 MB), and a run that
//! ends early moves its blocks together when it finishes.

use std::mem::MaybeUninit;

use crate::error::CdprError;

/// The error of a run whose record does not fit in memory: `parameter` is
/// the input that set its size, `what` the size in words.
pub fn no_room(parameter: &str, what: impl std::fmt::Display) -> CdprError {
    CdprError::invalid(parameter, format!("not enough memory to record {what}"))
}

/// Writes a run's rows: one row of every block per [`Recorder::push`].
#[derive(Debug)]
pub struct Recorder<const B: usize> {
    data: Vec<f64>,
    widths: [usize; B],
    /// Where each block starts in `data`'s capacity (elements).
    starts: [usize; B],
    capacity: usize,
    rows: usize,
}

impl<const B: usize> Recorder<B> {
    /// Room for `capacity` rows of blocks `widths` wide, reserved at once;
    /// `None` where the size overflows (`usize`, or `isize::MAX` bytes) or
    /// the allocator refuses it (the caller says so as an error, rather
    /// than the process aborting). Under overcommit a reservation can
    /// succeed and the pages still fail when first written.
    pub fn new(capacity: usize, widths: [usize; B]) -> Option<Self> {
        let mut starts = [0; B];
        let mut at = 0usize;
        for (s, w) in starts.iter_mut().zip(widths) {
            *s = at;
            at = at.checked_add(capacity.checked_mul(w)?)?;
        }
        let mut data = Vec::new();
        data.try_reserve_exact(at).ok()?;
        Some(Self {
            data,
            widths,
            starts,
            capacity,
            rows: 0,
        })
    }

    /// Record one row: `parts[b]`, exactly `widths[b]` numbers, to block
    /// `b`. Panics past the capacity or on a part of the wrong length
    /// (either would break the layout that [`Recorder::finish`] relies on).
    // Inlined, so that the copies' lengths are the callers' constants.
    #[inline(always)]
    pub fn push(&mut self, parts: [&[f64]; B]) {
        assert!(self.rows < self.capacity, "record full");
        let spare = self.data.spare_capacity_mut();
        for (b, part) in parts.into_iter().enumerate() {
            // The part's length, not the stored width, sizes the copy: it is
            // a constant where the caller's rows are fixed-size vectors, so
            // the copy unrolls.
            let w = part.len();
            assert_eq!(w, self.widths[b], "block {b}'s row");
            let at = self.starts[b] + self.rows * w;
            for (d, &x) in spare[at..at + w].iter_mut().zip(part) {
                d.write(x);
            }
        }
        self.rows += 1;
    }

    /// The rows written so far.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// The record of the rows pushed; blocks of a short run moved together
    /// and the rest of the reservation given back.
    pub fn finish(mut self) -> Record<B> {
        let rows = self.rows;
        let spare: &mut [MaybeUninit<f64>] = self.data.spare_capacity_mut();
        let mut at = 0;
        for (&start, &w) in self.starts.iter().zip(&self.widths) {
            let n = rows * w;
            if start != at {
                spare.copy_within(start..start + n, at);
            }
            at += n;
        }
        // SAFETY: `push` wrote rows `0..rows` of every block, that is
        // `start..start + rows * w` for each, and the moves above made them
        // the first `at` elements in block order.
        unsafe { self.data.set_len(at) };
        if rows < self.capacity {
            self.data.shrink_to_fit();
        }
        Record {
            data: self.data,
            widths: self.widths,
            rows,
        }
    }
}

/// A finished record: `B` blocks of `rows` rows each, one after another.
#[derive(Debug, Clone, PartialEq)]
pub struct Record<const B: usize> {
    data: Vec<f64>,
    widths: [usize; B],
    rows: usize,
}

impl<const B: usize> Record<B> {
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Block `b`'s first element and width.
    pub fn layout(&self, b: usize) -> (usize, usize) {
        let start = self.rows * self.widths[..b].iter().sum::<usize>();
        (start, self.widths[b])
    }

    /// Block `b`, `rows x widths[b]` row-major.
    pub fn block(&self, b: usize) -> &[f64] {
        let (start, w) = self.layout(b);
        &self.data[start..start + self.rows * w]
    }

    /// The whole buffer, blocks in order (see [`Record::layout`]).
    pub fn into_data(self) -> Vec<f64> {
        self.data
    }

    /// The buffer's reserved capacity (elements).
    pub fn capacity(&self) -> usize {
        self.data.capacity()
    }
}

/// A run's record blocks by name, from one list: `BLOCKS` (the names in
/// order), an accessor per block returning it (`self.record.block(i)`), so
/// names and indices cannot drift apart, and `rows()`. Used inside the
/// `impl` of a type with a `record: Record<B>` field.
macro_rules! record_blocks {
    ($($(#[doc = $doc:literal])* $name:ident),+ $(,)?) => {
        /// The record's blocks, in order.
        pub const BLOCKS: [&'static str; [$(stringify!($name)),+].len()] =
            [$(stringify!($name)),+];
        /// The rows recorded.
        pub fn rows(&self) -> usize {
            self.record.rows()
        }
        $crate::record::record_blocks!(@at 0usize; $($(#[doc = $doc])* $name),+);
    };
    (@at $i:expr; $(#[doc = $doc:literal])* $name:ident $(, $($rest:tt)*)?) => {
        $(#[doc = $doc])*
        pub fn $name(&self) -> &[f64] {
            self.record.block($i)
        }
        $($crate::record::record_blocks!(@at $i + 1; $($rest)*);)?
    };
}
pub(crate) use record_blocks;

#[cfg(test)]
mod tests {
    use super::*;

    /// Rows through the recorder against the same rows pushed column by
    /// column into plain vectors, for a full and for a short run.
    #[test]
    fn blocks_hold_the_rows_pushed() {
        for (capacity, rows) in [(5, 5), (7, 3), (4, 0)] {
            let mut r = Recorder::new(capacity, [1, 3, 2]).unwrap();
            let mut cols = [Vec::new(), Vec::new(), Vec::new()];
            for k in 0..rows {
                let t = k as f64;
                let a = [10.0 * t, 10.0 * t + 1.0, 10.0 * t + 2.0];
                let b = [-t, t * t];
                r.push([&[t], &a, &b]);
                cols[0].push(t);
                cols[1].extend_from_slice(&a);
                cols[2].extend_from_slice(&b);
            }
            assert_eq!(r.rows(), rows);
            let rec = r.finish();
            assert_eq!(rec.rows(), rows);
            for (b, col) in cols.iter().enumerate() {
                assert_eq!(rec.block(b), col.as_slice(), "{capacity} {rows} {b}");
            }
            assert_eq!(rec.layout(2), (4 * rows, 2));
            if rows < capacity {
                assert_eq!(rec.capacity(), 6 * rows, "reservation given back");
            }
            let all: Vec<f64> = cols.concat();
            assert_eq!(rec.into_data(), all);
        }
    }

    struct Two {
        record: Record<2>,
    }

    impl Two {
        record_blocks! {
            /// The first.
            a,
            b,
        }
    }

    #[test]
    fn named_blocks_follow_their_list() {
        let mut r = Recorder::new(2, [1, 2]).unwrap();
        r.push([&[1.0], &[2.0, 3.0]]);
        r.push([&[4.0], &[5.0, 6.0]]);
        let two = Two { record: r.finish() };
        assert_eq!(Two::BLOCKS, ["a", "b"]);
        assert_eq!(two.rows(), 2);
        assert_eq!(two.a(), &[1.0, 4.0]);
        assert_eq!(two.b(), &[2.0, 3.0, 5.0, 6.0]);
    }

    #[test]
    fn a_record_too_large_is_refused_not_aborted() {
        assert!(Recorder::new(usize::MAX / 2, [1, 2]).is_none());
        assert!(Recorder::new(1 << 60, [1]).is_none());
        assert!(Recorder::new(0, [1, 2]).is_some());
    }

    #[test]
    #[should_panic(expected = "block 1's row")]
    fn a_short_part_is_refused() {
        let mut r = Recorder::new(2, [1, 2]).unwrap();
        r.push([&[0.0], &[1.0]]);
    }

    #[test]
    #[should_panic(expected = "record full")]
    fn pushing_past_the_capacity_is_refused() {
        let mut r = Recorder::new(1, [1]).unwrap();
        r.push([&[0.0]]);
        r.push([&[1.0]]);
    }
}
