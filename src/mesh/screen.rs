//! Copy-and-screen: appends a caller's packed positions or triangles to a vector while testing
//! them against `Mesh::new`'s rule ([`Mesh::accepts_position`], [`Mesh::accepts_triangles`]),
//! in one pass, for `lm_mesh_create` (`ffi/args.rs`). The answer is only "all accepted" or
//! not: when a record is refused, `Mesh::new` runs on the copy to name the first offending
//! element with its usual message, so the fast paths never need to locate it.
//!
//! Three kernels, the same rule:
//! - [`Kernel::Scalar`]: blocks of [`BLOCK`] records copied with `memcpy`, each screened from
//!   the copy while it is in cache (branch-free; portable). On x86-64 the triangle screen does
//!   not vectorise well (SSE2 has no unsigned compare or min/max) and cost about half a copy
//!   more (docs/cpp.md, "Hand-over cost");
//! - [`Kernel::Avx2`] (x86-64 with AVX2, detected at run time): 8 triangles (24 indices, three
//!   256-bit vectors) or 8 coordinates per step are loaded once, tested in registers and stored,
//!   so the screen costs no memory traffic beyond the copy's;
//! - [`Kernel::Sse2`] (every x86-64 CPU): the same with 128-bit vectors, 4 triangles per step,
//!   the unsigned range test as a signed compare of values biased by 2^31.
//!
//! The SIMD kernels write arrays of [`STREAM_BYTES`] and more with non-temporal stores
//! ([`Stores::Streaming`]), as glibc's `memcpy` does for copies beyond the cache: the
//! destination's lines are then not read before they are written. On a 1 M-vertex grid that
//! took the positions' copy from about 1.5x a `memcpy` to about 0.8x (docs/cpp.md, "Hand-over
//! cost").

use glam::Vec3;

use super::Mesh;

/// Records per block of the scalar kernel: 48 KB of triangles, within L2.
pub(crate) const BLOCK: usize = 4096;

/// Arrays of at least this many bytes are written past the cache: beyond a core's share of a
/// typical last-level cache, the copy would not stay there for its next reader anyway.
pub(crate) const STREAM_BYTES: usize = 8 << 20;

/// How the SIMD kernels write the copy (the scalar kernel always goes through the cache).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Stores {
    Cached,
    /// Non-temporal 16-byte stores, where the destination is 16-byte aligned (else cached).
    Streaming,
}

impl Stores {
    /// Streaming for an array of at least [`STREAM_BYTES`].
    pub(crate) fn for_bytes(bytes: usize) -> Stores {
        if bytes >= STREAM_BYTES { Stores::Streaming } else { Stores::Cached }
    }

    /// Whether to stream into `to`: asked for, and `to` 16-byte aligned.
    fn stream_into<T>(self, to: *mut T) -> bool {
        self == Stores::Streaming && (to as usize).is_multiple_of(16)
    }
}

/// Which implementation screens the copy. [`Kernel::best`] picks one at run time; tests run
/// each in turn.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Kernel {
    Scalar,
    #[cfg(target_arch = "x86_64")]
    Avx2,
    #[cfg(target_arch = "x86_64")]
    Sse2,
}

impl Kernel {
    /// The fastest kernel this CPU runs, unless the environment variable
    /// `LAYERMESH_SCREEN_KERNEL` names another (`scalar`, `sse2`, `avx2`; an unknown name or one
    /// this CPU cannot run is ignored): for measuring the kernels against each other and for
    /// ruling one out. Read once per process.
    pub(crate) fn best() -> Kernel {
        static CHOSEN: std::sync::OnceLock<Kernel> = std::sync::OnceLock::new();
        *CHOSEN.get_or_init(|| {
            let asked = std::env::var("LAYERMESH_SCREEN_KERNEL").ok();
            Kernel::runnable()
                .into_iter()
                .find(|k| asked.as_deref() == Some(k.name()))
                .unwrap_or_else(Kernel::fastest)
        })
    }

    fn fastest() -> Kernel {
        #[cfg(target_arch = "x86_64")]
        return if std::is_x86_feature_detected!("avx2") { Kernel::Avx2 } else { Kernel::Sse2 };
        #[cfg(not(target_arch = "x86_64"))]
        Kernel::Scalar
    }

    fn name(self) -> &'static str {
        match self {
            Kernel::Scalar => "scalar",
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2 => "avx2",
            #[cfg(target_arch = "x86_64")]
            Kernel::Sse2 => "sse2",
        }
    }

    /// Every kernel this CPU runs.
    pub(crate) fn runnable() -> Vec<Kernel> {
        #[allow(unused_mut)]
        let mut ks = vec![Kernel::Scalar];
        #[cfg(target_arch = "x86_64")]
        {
            ks.push(Kernel::Sse2);
            if std::is_x86_feature_detected!("avx2") {
                ks.push(Kernel::Avx2);
            }
        }
        ks
    }
}

/// Appends `src` to `out` and says whether `Mesh::new` accepts every one of its triangles for
/// `vertex_count` vertices ([`Mesh::accepts_triangles`]). `out` must have room for `src` (the
/// caller reserved it fallibly): this never allocates.
pub(crate) fn copy_screened_triangles(
    kernel: Kernel,
    src: &[[u32; 3]],
    vertex_count: usize,
    out: &mut Vec<[u32; 3]>,
) -> bool {
    copy_screened_triangles_with(kernel, Stores::for_bytes(size_of_val(src)), src, vertex_count, out)
}

/// [`copy_screened_triangles`] with the stores chosen.
fn copy_screened_triangles_with(
    kernel: Kernel,
    stores: Stores,
    src: &[[u32; 3]],
    vertex_count: usize,
    out: &mut Vec<[u32; 3]>,
) -> bool {
    assert!(out.capacity() - out.len() >= src.len(), "copy_screened_triangles: room not reserved");
    match kernel {
        #[cfg(target_arch = "x86_64")]
        // No vertex: every triangle is refused, which the scalar rule says directly.
        Kernel::Avx2 if vertex_count > 0 => {
            // SAFETY: Kernel::Avx2 comes from `best`/`runnable`, which detected AVX2.
            unsafe { avx2::copy_triangles(src, vertex_count, out, stores) }
        }
        #[cfg(target_arch = "x86_64")]
        // SAFETY: SSE2 is part of x86-64's baseline.
        Kernel::Sse2 if vertex_count > 0 => unsafe { sse2::copy_triangles(src, vertex_count, out, stores) },
        _ => {
            let mut all = true;
            for block in src.chunks(BLOCK) {
                let start = out.len();
                out.extend_from_slice(block);
                all &= Mesh::accepts_triangles(&out[start..], vertex_count);
            }
            all
        }
    }
}

/// Appends `src` to `out` and says whether every position is finite
/// ([`Mesh::accepts_position`]). `out` must have room for `src`, as in
/// [`copy_screened_triangles`].
pub(crate) fn copy_screened_positions(kernel: Kernel, src: &[Vec3], out: &mut Vec<Vec3>) -> bool {
    copy_screened_positions_with(kernel, Stores::for_bytes(size_of_val(src)), src, out)
}

/// [`copy_screened_positions`] with the stores chosen.
fn copy_screened_positions_with(kernel: Kernel, stores: Stores, src: &[Vec3], out: &mut Vec<Vec3>) -> bool {
    assert!(out.capacity() - out.len() >= src.len(), "copy_screened_positions: room not reserved");
    match kernel {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: Kernel::Avx2 comes from `best`/`runnable`, which detected AVX2.
        Kernel::Avx2 => unsafe { avx2::copy_positions(src, out, stores) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: SSE2 is part of x86-64's baseline.
        Kernel::Sse2 => unsafe { sse2::copy_positions(src, out, stores) },
        Kernel::Scalar => {
            let mut all = true;
            for block in src.chunks(BLOCK) {
                let start = out.len();
                out.extend_from_slice(block);
                all &= Mesh::accepts_positions(&out[start..]);
            }
            all
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    use glam::Vec3;

    use super::{Mesh, Stores};

    /// Stores the 8 u32 of `v` at `to`: as two non-temporal halves when `stream` (`to` 16-byte
    /// aligned), else through the cache.
    ///
    /// # Safety
    /// `to` must be valid for 8 u32 writes; the CPU must support AVX2.
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn put(to: *mut u32, v: __m256i, stream: bool) {
        // SAFETY: the caller's 8 writable u32; `stream` only when aligned (`Stores::stream_into`).
        unsafe {
            if stream {
                _mm_stream_si128(to.cast(), _mm256_castsi256_si128(v));
                _mm_stream_si128(to.add(4).cast(), _mm256_extracti128_si256::<1>(v));
            } else {
                _mm256_storeu_si256(to.cast(), v);
            }
        }
    }

    /// Lane masks of the distinct-vertex test over the flat index stream x (x[3t..3t+3] is
    /// triangle t), for the three 8-lane vectors of a 24-index step: `NEXT` selects the lanes
    /// compared with x[i + 1] (a == b, b == c: i % 3 != 2), `NEXT2` those compared with x[i + 2]
    /// (a == c: i % 3 == 0). The comparisons of the other lanes straddle two triangles.
    const fn lane_masks(next2: bool) -> [[i32; 8]; 3] {
        let mut m = [[0; 8]; 3];
        let mut i = 0;
        while i < 24 {
            let on = if next2 { i % 3 == 0 } else { i % 3 != 2 };
            m[i / 8][i % 8] = if on { -1 } else { 0 };
            i += 1;
        }
        m
    }
    const NEXT: [[i32; 8]; 3] = lane_masks(false);
    const NEXT2: [[i32; 8]; 3] = lane_masks(true);

    /// `copy_screened_triangles` for `vertex_count > 0`.
    ///
    /// # Safety
    /// The CPU must support AVX2; `out` must have room for `src`.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn copy_triangles(
        src: &[[u32; 3]],
        vertex_count: usize,
        out: &mut Vec<[u32; 3]>,
        stores: Stores,
    ) -> bool {
        // The largest index in range; above u32::MAX vertices every index is.
        let max_index = u32::try_from(vertex_count - 1).unwrap_or(u32::MAX);
        let x = src.as_flattened();
        let limit = _mm256_set1_epi32(max_index as i32);
        let mask = |m: &[i32; 8]| {
            // SAFETY: reads the 8 i32 of `m` (unaligned load).
            unsafe { _mm256_loadu_si256(m.as_ptr().cast()) }
        };
        let next = [mask(&NEXT[0]), mask(&NEXT[1]), mask(&NEXT[2])];
        let next2 = [mask(&NEXT2[0]), mask(&NEXT2[1]), mask(&NEXT2[2])];
        let mut bad = _mm256_setzero_si256();
        // A step reads x[24s .. 24s + 26] (the shifted loads run two indices past the step):
        // steps while that lies within x; the rest (at most 9 triangles) goes to the scalar rule.
        let steps = x.len().saturating_sub(2) / 24;
        let from = x.as_ptr();
        // SAFETY: the caller reserved room for src after out.len().
        let to = unsafe { out.as_mut_ptr().add(out.len()) }.cast::<u32>();
        let stream = stores.stream_into(to);
        for s in 0..steps {
            for j in 0..3 {
                let i = 24 * s + 8 * j;
                // SAFETY: i + 2 + 8 <= 24 s + 26 <= x.len() (the bound on `steps`): all three
                // unaligned loads read within x; the store writes 8 u32 of the reserved room.
                let (v, v1, v2) = unsafe {
                    let p = from.add(i);
                    let v = _mm256_loadu_si256(p.cast());
                    put(to.add(i), v, stream);
                    (v, _mm256_loadu_si256(p.add(1).cast()), _mm256_loadu_si256(p.add(2).cast()))
                };
                // Range: max(v, limit) == limit exactly when v <= limit (unsigned), so the xor
                // is non-zero in a lane whose index is out of range.
                let out_of_range = _mm256_xor_si256(_mm256_max_epu32(v, limit), limit);
                let repeated = _mm256_or_si256(
                    _mm256_and_si256(_mm256_cmpeq_epi32(v, v1), next[j]),
                    _mm256_and_si256(_mm256_cmpeq_epi32(v, v2), next2[j]),
                );
                bad = _mm256_or_si256(bad, _mm256_or_si256(out_of_range, repeated));
            }
        }
        if stream {
            // The streamed stores are ordered before any later store (and so before the mesh
            // is handed to another thread).
            _mm_sfence();
        }
        let done = 8 * steps;
        // SAFETY: the first 24 * steps indices of the reserved room were written above.
        unsafe { out.set_len(out.len() + done) };
        let start = out.len();
        out.extend_from_slice(&src[done..]);
        _mm256_testz_si256(bad, bad) == 1 && Mesh::accepts_triangles(&out[start..], vertex_count)
    }

    /// `copy_screened_positions`: every coordinate's bits, as u32 lanes, have an exponent
    /// below all ones (not NaN or infinity).
    ///
    /// # Safety
    /// The CPU must support AVX2; `out` must have room for `src`.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn copy_positions(src: &[Vec3], out: &mut Vec<Vec3>, stores: Stores) -> bool {
        // Vec3 is three packed f32 (glam's scalar Vec3, repr(C), size 12, align 4).
        const _: () = assert!(std::mem::size_of::<Vec3>() == 12 && std::mem::align_of::<Vec3>() == 4);
        let words = 3 * src.len();
        let from = src.as_ptr().cast::<u32>();
        // SAFETY: the caller reserved room for src after out.len().
        let to = unsafe { out.as_mut_ptr().add(out.len()) }.cast::<u32>();
        let stream = stores.stream_into(to);
        let abs = _mm256_set1_epi32(0x7fff_ffff);
        let largest_finite = _mm256_set1_epi32(0x7f7f_ffff);
        let mut bad = _mm256_setzero_si256();
        let steps = words / 8;
        for s in 0..steps {
            // SAFETY: 8 s + 8 <= words: the load reads within src, the store writes 8 u32 of
            // the reserved room.
            let v = unsafe {
                let v = _mm256_loadu_si256(from.add(8 * s).cast());
                put(to.add(8 * s), v, stream);
                v
            };
            // |x|'s bits above the largest finite float's: NaN or infinity (both operands are
            // non-negative as i32, so the signed compare orders them as unsigned).
            bad = _mm256_or_si256(bad, _mm256_cmpgt_epi32(_mm256_and_si256(v, abs), largest_finite));
        }
        let tail_words = words - 8 * steps;
        // SAFETY: the remaining tail_words u32 of src into the reserved room, then every
        // position of src is written (whole records: 3 * src.len() words).
        unsafe {
            std::ptr::copy_nonoverlapping(from.add(8 * steps), to.add(8 * steps), tail_words);
            if stream {
                _mm_sfence();
            }
            out.set_len(out.len() + src.len());
        }
        // The records holding the unscreened tail words (at most 3; re-testing a screened
        // coordinate changes nothing).
        _mm256_testz_si256(bad, bad) == 1 && Mesh::accepts_positions(&src[8 * steps / 3..])
    }
}

/// The AVX2 kernels' SSE2 twins (see there): SSE2 is part of x86-64's baseline, so every
/// x86-64 CPU runs them without detection.
#[cfg(target_arch = "x86_64")]
mod sse2 {
    use std::arch::x86_64::*;

    use glam::Vec3;

    use super::{Mesh, Stores};

    /// Stores the 4 u32 of `v` at `to`: non-temporal when `stream` (`to` 16-byte aligned), else
    /// through the cache.
    ///
    /// # Safety
    /// `to` must be valid for 4 u32 writes.
    #[inline]
    #[target_feature(enable = "sse2")]
    unsafe fn put(to: *mut u32, v: __m128i, stream: bool) {
        // SAFETY: the caller's 4 writable u32; `stream` only when aligned (`Stores::stream_into`).
        unsafe {
            if stream {
                _mm_stream_si128(to.cast(), v);
            } else {
                _mm_storeu_si128(to.cast(), v);
            }
        }
    }

    /// The 4-lane version of the AVX2 masks, over a 12-index step.
    const fn lane_masks(next2: bool) -> [[i32; 4]; 3] {
        let mut m = [[0; 4]; 3];
        let mut i = 0;
        while i < 12 {
            let on = if next2 { i % 3 == 0 } else { i % 3 != 2 };
            m[i / 4][i % 4] = if on { -1 } else { 0 };
            i += 1;
        }
        m
    }
    const NEXT: [[i32; 4]; 3] = lane_masks(false);
    const NEXT2: [[i32; 4]; 3] = lane_masks(true);

    /// `copy_screened_triangles` for `vertex_count > 0`.
    ///
    /// # Safety
    /// The CPU must support SSE2 (every x86-64 CPU does); `out` must have room for `src`.
    #[target_feature(enable = "sse2")]
    pub(super) unsafe fn copy_triangles(
        src: &[[u32; 3]],
        vertex_count: usize,
        out: &mut Vec<[u32; 3]>,
        stores: Stores,
    ) -> bool {
        let max_index = u32::try_from(vertex_count - 1).unwrap_or(u32::MAX);
        let x = src.as_flattened();
        // x <= max_index (unsigned) as a signed compare: both sides xor 2^31.
        let bias = _mm_set1_epi32(i32::MIN);
        let limit = _mm_xor_si128(_mm_set1_epi32(max_index as i32), bias);
        let mask = |m: &[i32; 4]| {
            // SAFETY: reads the 4 i32 of `m` (unaligned load).
            unsafe { _mm_loadu_si128(m.as_ptr().cast()) }
        };
        let next = [mask(&NEXT[0]), mask(&NEXT[1]), mask(&NEXT[2])];
        let next2 = [mask(&NEXT2[0]), mask(&NEXT2[1]), mask(&NEXT2[2])];
        let mut bad = _mm_setzero_si128();
        // A step reads x[12s .. 12s + 14]; the rest (at most 4 triangles) goes to the scalar rule.
        let steps = x.len().saturating_sub(2) / 12;
        let from = x.as_ptr();
        // SAFETY: the caller reserved room for src after out.len().
        let to = unsafe { out.as_mut_ptr().add(out.len()) }.cast::<u32>();
        let stream = stores.stream_into(to);
        for s in 0..steps {
            for j in 0..3 {
                let i = 12 * s + 4 * j;
                // SAFETY: i + 2 + 4 <= 12 s + 14 <= x.len() (the bound on `steps`): all three
                // unaligned loads read within x; the store writes 4 u32 of the reserved room.
                let (v, v1, v2) = unsafe {
                    let p = from.add(i);
                    let v = _mm_loadu_si128(p.cast());
                    put(to.add(i), v, stream);
                    (v, _mm_loadu_si128(p.add(1).cast()), _mm_loadu_si128(p.add(2).cast()))
                };
                let out_of_range = _mm_cmpgt_epi32(_mm_xor_si128(v, bias), limit);
                let repeated = _mm_or_si128(
                    _mm_and_si128(_mm_cmpeq_epi32(v, v1), next[j]),
                    _mm_and_si128(_mm_cmpeq_epi32(v, v2), next2[j]),
                );
                bad = _mm_or_si128(bad, _mm_or_si128(out_of_range, repeated));
            }
        }
        if stream {
            _mm_sfence();
        }
        let done = 4 * steps;
        // SAFETY: the first 12 * steps indices of the reserved room were written above.
        unsafe { out.set_len(out.len() + done) };
        let start = out.len();
        out.extend_from_slice(&src[done..]);
        _mm_movemask_epi8(bad) == 0 && Mesh::accepts_triangles(&out[start..], vertex_count)
    }

    /// `copy_screened_positions`.
    ///
    /// # Safety
    /// The CPU must support SSE2 (every x86-64 CPU does); `out` must have room for `src`.
    #[target_feature(enable = "sse2")]
    pub(super) unsafe fn copy_positions(src: &[Vec3], out: &mut Vec<Vec3>, stores: Stores) -> bool {
        let words = 3 * src.len();
        let from = src.as_ptr().cast::<u32>();
        // SAFETY: the caller reserved room for src after out.len().
        let to = unsafe { out.as_mut_ptr().add(out.len()) }.cast::<u32>();
        let stream = stores.stream_into(to);
        let abs = _mm_set1_epi32(0x7fff_ffff);
        let largest_finite = _mm_set1_epi32(0x7f7f_ffff);
        let mut bad = _mm_setzero_si128();
        let steps = words / 4;
        for s in 0..steps {
            // SAFETY: 4 s + 4 <= words: the load reads within src, the store writes 4 u32 of
            // the reserved room.
            let v = unsafe {
                let v = _mm_loadu_si128(from.add(4 * s).cast());
                put(to.add(4 * s), v, stream);
                v
            };
            bad = _mm_or_si128(bad, _mm_cmpgt_epi32(_mm_and_si128(v, abs), largest_finite));
        }
        // SAFETY: the remaining words of src into the reserved room; then every position of
        // src is written.
        unsafe {
            std::ptr::copy_nonoverlapping(from.add(4 * steps), to.add(4 * steps), words - 4 * steps);
            if stream {
                _mm_sfence();
            }
            out.set_len(out.len() + src.len());
        }
        _mm_movemask_epi8(bad) == 0 && Mesh::accepts_positions(&src[4 * steps / 3..])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sampling::splitmix;

    /// The rule of `Mesh::new`, written out per triangle (independent of every kernel).
    fn brute_triangles(ts: &[[u32; 3]], n: usize) -> bool {
        ts.iter().all(|t| t.iter().all(|&i| (i as usize) < n) && t[0] != t[1] && t[0] != t[2] && t[1] != t[2])
    }

    /// Triangles of distinct indices below `n` (any indices when n < 3).
    fn random_triangles(count: usize, n: usize, seed: u64) -> Vec<[u32; 3]> {
        let mut s = seed;
        let mut next = |m: usize| {
            s = splitmix(s);
            (s % m.max(1) as u64) as u32
        };
        (0..count)
            .map(|_| {
                loop {
                    let t = [next(n), next(n), next(n)];
                    if n < 3 || (t[0] != t[1] && t[0] != t[2] && t[1] != t[2]) {
                        break t;
                    }
                }
            })
            .collect()
    }

    /// An output vector with room for `len` records after a prefix of copies of `first`: one
    /// or two when not `aligned` (the destination off a 16-byte boundary, so stores go through
    /// the cache), else as many (0 to 3) as put the destination on a 16-byte boundary, where
    /// streaming stores are taken.
    fn output_after_prefix<T: Copy>(first: T, len: usize, aligned: bool) -> Vec<T> {
        assert_eq!(size_of::<T>(), 12);
        let mut out = Vec::with_capacity(4 + len);
        let base = out.as_ptr() as usize;
        let fill = if aligned {
            (0..4).find(|k| (base + 12 * k).is_multiple_of(16)).expect("a 4-byte aligned vector")
        } else if (base + 12).is_multiple_of(16) {
            2
        } else {
            1
        };
        out.extend(std::iter::repeat_n(first, fill));
        out
    }

    /// The ways a kernel is run: stores through the cache and streaming ones, each into an
    /// unaligned destination (streaming then falls back) and a 16-byte aligned one.
    const STORES: [(Stores, bool); 4] = [
        (Stores::Cached, false),
        (Stores::Cached, true),
        (Stores::Streaming, false),
        (Stores::Streaming, true),
    ];

    /// Runs `kernel` on `ts` after a prefix already in the output, every way of `STORES`, and
    /// checks the copy and the answer against the brute-force rule.
    fn check_triangles(kernel: Kernel, ts: &[[u32; 3]], n: usize, what: &str) {
        for (stores, aligned) in STORES {
            let prefix = [7, 8, 9];
            let mut out = output_after_prefix(prefix, ts.len(), aligned);
            let fill = out.len();
            let accepted = copy_screened_triangles_with(kernel, stores, ts, n, &mut out);
            let how = format!("{kernel:?}, {stores:?}, prefix {fill}: {what}");
            assert_eq!(accepted, brute_triangles(ts, n), "{how}, {} triangles, {n} vertices", ts.len());
            assert_eq!(accepted, Mesh::accepts_triangles(ts, n), "{how}");
            assert!(out[..fill].iter().all(|&t| t == prefix), "{how}: the prefix is kept");
            assert_eq!(&out[fill..], ts, "{how}: the copy");
        }
    }

    /// Every defect the rule refuses, planted in every corner of triangle `t` in turn: an
    /// index equal to the vertex count, u32::MAX, and a repeated vertex in each position.
    fn planted(ts: &[[u32; 3]], t: usize, n: usize) -> Vec<(Vec<[u32; 3]>, String)> {
        let mut cases = Vec::new();
        for corner in 0..3 {
            let mut values = vec![u32::MAX];
            if let Ok(n) = u32::try_from(n) {
                values.push(n);
            }
            for v in values {
                let mut bad = ts.to_vec();
                bad[t][corner] = v;
                cases.push((bad, format!("triangle {t} corner {corner} = {v}")));
            }
            let mut rep = ts.to_vec();
            let other = (corner + 1) % 3;
            rep[t][corner] = rep[t][other];
            cases.push((rep, format!("triangle {t} corner {corner} repeats corner {other}")));
        }
        cases
    }

    #[test]
    fn triangle_kernels_agree_with_the_rule_at_every_lane_and_block_boundary() {
        let kernels = Kernel::runnable();
        if !kernels.iter().any(|k| k.name() == "avx2") {
            eprintln!("note: this CPU has no AVX2: its kernel is not tested here ({kernels:?})");
        }
        let counts = [0, 1, 2, 3, 4, 5, 1000, u32::MAX as usize, u32::MAX as usize + 1];
        for &kernel in &kernels {
            // Small arrays: every triangle, hence every lane of the 24-index step and every
            // length of the scalar tail.
            for len in 0..=40 {
                for (k, &n) in counts.iter().enumerate() {
                    let ts = random_triangles(len, n.min(1 << 20), (len * 31 + k) as u64);
                    check_triangles(kernel, &ts, n, "random");
                    for t in 0..len {
                        for (bad, what) in planted(&ts, t, n) {
                            check_triangles(kernel, &bad, n, &what);
                        }
                    }
                }
            }
            // Across blocks of the scalar kernel, the last partial one included.
            let len = 2 * BLOCK + 5;
            for n in [3, 50_000, u32::MAX as usize] {
                let ts = random_triangles(len, n.min(1 << 20), n as u64);
                check_triangles(kernel, &ts, n, "random");
                let near = |b: usize| b.saturating_sub(9)..(b + 9).min(len);
                let mut at: Vec<usize> =
                    near(0).chain(near(BLOCK)).chain(near(2 * BLOCK)).chain(near(len)).collect();
                at.dedup();
                for t in at {
                    for (bad, what) in planted(&ts, t, n) {
                        check_triangles(kernel, &bad, n, &what);
                    }
                }
            }
            // Arbitrary indices over few vertices: most triangles refused, some accepted.
            for seed in 0..200u64 {
                let len = (splitmix(seed) % 30) as usize;
                let ts = random_triangles(len, 2, seed);
                let ts: Vec<[u32; 3]> =
                    ts.iter().enumerate().map(|(i, t)| t.map(|v| v + (i % 3) as u32)).collect();
                for n in [3, 4, 5] {
                    check_triangles(kernel, &ts, n, "few vertices");
                }
            }
        }
    }

    fn check_positions(kernel: Kernel, ps: &[Vec3], what: &str) {
        for (stores, aligned) in STORES {
            let mut out = output_after_prefix(Vec3::new(f32::NAN, 1.0, 2.0), ps.len(), aligned);
            let fill = out.len();
            let accepted = copy_screened_positions_with(kernel, stores, ps, &mut out);
            let how = format!("{kernel:?}, {stores:?}, prefix {fill}: {what}");
            let brute = ps.iter().all(|p| p.to_array().iter().all(|x| x.is_finite()));
            assert_eq!(accepted, brute, "{how}, {} positions", ps.len());
            assert!(out[..fill].iter().all(|p| p.x.is_nan() && p.y == 1.0), "{how}: the prefix is kept");
            let bits = |v: &[Vec3]| v.iter().flat_map(|p| p.to_array().map(f32::to_bits)).collect::<Vec<_>>();
            assert_eq!(bits(&out[fill..]), bits(ps), "{how}: the copy, bit for bit");
        }
    }

    #[test]
    fn position_kernels_agree_with_the_rule_at_every_lane_and_block_boundary() {
        let finite = [0.0, -0.0, 1.5, -3.0, f32::MIN_POSITIVE / 2.0, f32::MAX, f32::MIN, f32::EPSILON];
        let refused = [f32::NAN, -f32::NAN, f32::INFINITY, f32::NEG_INFINITY, f32::from_bits(0x7f80_0001)];
        let positions = |len: usize, seed: u64| -> Vec<Vec3> {
            (0..len)
                .map(|i| {
                    let r =
                        |c: u64| finite[(splitmix(seed ^ (3 * i as u64 + c)) % finite.len() as u64) as usize];
                    Vec3::new(r(0), r(1), r(2))
                })
                .collect()
        };
        assert_eq!(Stores::for_bytes(STREAM_BYTES - 1), Stores::Cached);
        assert_eq!(Stores::for_bytes(STREAM_BYTES), Stores::Streaming);
        for kernel in Kernel::runnable() {
            for len in (0..=20).chain([BLOCK - 1, BLOCK, BLOCK + 1, 2 * BLOCK + 5]) {
                let ps = positions(len, len as u64);
                check_positions(kernel, &ps, "finite");
                let at: Vec<usize> = if len <= 20 {
                    (0..len).collect()
                } else {
                    [0, 1, 2, 3, BLOCK - 1, BLOCK, len - 3, len - 2, len - 1]
                        .into_iter()
                        .filter(|&i| i < len)
                        .collect()
                };
                for i in at {
                    for c in 0..3 {
                        for &x in &refused {
                            let mut bad = ps.clone();
                            bad[i][c] = x;
                            check_positions(kernel, &bad, &format!("positions[{i}][{c}] = {x}"));
                        }
                    }
                }
            }
        }
    }
}
