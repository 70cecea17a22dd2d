//! A population buffer laid at a chosen place in the 4 KiB page: see
//! [`Planes`].

use std::ops::{Deref, DerefMut};

use crate::real::Real;

/// One of a [`super::CpuGrid`]'s two population buffers: `len` values
/// starting `phase` bytes past a 4 KiB boundary, whatever address the
/// allocator returned. The stream-collide kernel loads from one buffer and
/// stores to the other at the same cell (a direction along z reads
/// `nx * ny` cells back, a multiple of 4 KiB on a 128^3 or 256^3 grid).
/// Two large allocations usually start at the same place in the page, so a
/// load and a pending store then share their address's low 12 bits, which
/// the core takes for a possible overlap and makes the load wait. Buffer 0
/// starts on a page, buffer 1 half a page on (docs/performance.md, "Chunks
/// of one register, planes an odd number of lines apart, buffers half a
/// page apart").
#[derive(Debug)]
pub(crate) struct Planes<R> {
    data: Vec<R>,
    off: usize,
    len: usize,
    phase: usize,
}

impl<R: Real> Planes<R> {
    /// The place in the page of buffer `i`.
    pub(crate) fn phase_of(i: usize) -> usize {
        if i == 0 { 0 } else { 2048 }
    }

    /// `len` zeros from `phase` bytes (a multiple of the value size) past a
    /// 4 KiB boundary.
    pub(crate) fn zeroed(len: usize, phase: usize) -> Self {
        Self::filled(len, phase, R::zero())
    }
}

impl<R: Clone> Planes<R> {
    /// `len` copies of `v` from `phase` bytes past a 4 KiB boundary.
    fn filled(len: usize, phase: usize, v: R) -> Self {
        let size = std::mem::size_of::<R>();
        let data = vec![v; len + 4096 / size];
        let addr = data.as_ptr() as usize;
        // Allocations are aligned to the value size, so the gap is a whole
        // number of values.
        let off = (phase + 4096 - addr % 4096) % 4096 / size;
        Self { data, off, len, phase }
    }
}

impl<R> Deref for Planes<R> {
    type Target = [R];
    fn deref(&self) -> &[R] {
        &self.data[self.off..self.off + self.len]
    }
}

impl<R> DerefMut for Planes<R> {
    fn deref_mut(&mut self) -> &mut [R] {
        &mut self.data[self.off..self.off + self.len]
    }
}

impl<R: Clone> Clone for Planes<R> {
    /// A copy at the same place in its own page (not a copy of the vector,
    /// whose new address would move the values' place in the page).
    fn clone(&self) -> Self {
        let mut c = Self::filled(self.len, self.phase, self.data[0].clone());
        c.clone_from_slice(self);
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each buffer starts where it was asked to in its page, and keeps its
    /// values and place when cloned.
    #[test]
    fn buffers_start_at_their_phase_and_clone_there() {
        for i in 0..2 {
            for len in [1usize, 17, 1000, 300_000] {
                let mut p = Planes::<f32>::zeroed(len, Planes::<f32>::phase_of(i));
                assert_eq!(p.len(), len);
                assert_eq!(p.as_ptr() as usize % 4096, Planes::<f32>::phase_of(i), "f32, buffer {i}, {len} values");
                for (k, v) in p.iter_mut().enumerate() {
                    *v = k as f32;
                }
                let c = p.clone();
                assert_eq!(c.as_ptr() as usize % 4096, Planes::<f32>::phase_of(i));
                assert_eq!(&c[..], &p[..]);
                let d = Planes::<f64>::zeroed(len, Planes::<f64>::phase_of(i));
                assert_eq!(d.as_ptr() as usize % 4096, Planes::<f64>::phase_of(i), "f64, buffer {i}, {len} values");
                assert!(d.iter().all(|&v| v == 0.0));
            }
        }
    }
}
