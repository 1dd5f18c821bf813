//! Radix sort of packed `u64` keys, shared by the voxel grid and the batched k-NN.

use rayon::prelude::*;

/// Bits needed to represent values `0..count`.
pub(crate) fn bits_for(count: u128) -> u32 {
    if count <= 1 {
        0
    } else {
        128 - (count - 1).leading_zeros()
    }
}

/// `v.floor()` as an integer for finite `v` with `|v| < 2^62`, inline (baseline x86-64 has no
/// SSE4.1 `roundss`, so `f32::floor` is a libm call).
#[inline]
pub(crate) fn floor_i64(v: f32) -> i64 {
    let t = v as i64; // truncates toward zero
    if (t as f32) > v { t - 1 } else { t }
}

/// Below this magnitude [`floor_biased`] is exact: `2^22 - 1`, so that `round(t) + 2^22` stays
/// below `2^23` (at `2^22 - 0.5` it would round up to `2^24`'s exponent).
pub(crate) const SMALL: f32 = 4_194_303.0;

/// `floor(t) + 2^22` as a `u32`, for `|t| < 2^22 - 1` ([`SMALL`]), in float and bit arithmetic
/// only, so that a loop of it vectorises on baseline x86-64 (which has no packed float-to-int64
/// conversion and no `roundps`): `t + 1.5·2^23` holds `round(t) + 2^22` in its mantissa bits,
/// and one is taken off where that rounded up.
#[inline]
pub(crate) fn floor_biased(t: f32) -> u32 {
    const MAGIC: f32 = 12_582_912.0; // 1.5 * 2^23
    let u = t + MAGIC;
    (u.to_bits() & 0x7f_ffff).wrapping_sub(u32::from((u - MAGIC) > t))
}

/// The keys `key_of(0..n)` (values below `2^hi`), sorted by bits `lo..hi`, stable, without
/// materialising them unsorted: a counting pass, then a parallel scatter straight into the
/// buckets of the top digit (each fixed chunk of indices owns disjoint slices of every bucket,
/// so the scatter is stable and independent of the thread count), then the buckets sorted by
/// LSD radix in parallel. Peak memory is the one output array.
pub(crate) fn sorted_keys(
    n: usize,
    key_of: impl Fn(usize) -> u64 + Sync,
    lo: u32,
    hi: u32,
) -> Vec<u64> {
    const CH: usize = 1 << 16;
    if n < CH || hi.saturating_sub(lo) <= D {
        let mut v: Vec<u64> = (0..n)
            .into_par_iter()
            .with_min_len(4096)
            .map(&key_of)
            .collect();
        lsd(&mut v, lo, hi, &mut Scratch::default());
        return v;
    }
    // The top digit is 8 bits (there are more than D bits here): fixed-size counters and
    // slots, indexed without bounds checks.
    const NB: usize = 256;
    let shift = hi - 8;
    let digit = |x: u64| ((x >> shift) as usize) & (NB - 1);
    let nchunks = n.div_ceil(CH);
    let chunk = |c: usize| c * CH..((c + 1) * CH).min(n);
    let hists: Vec<[usize; NB]> = (0..nchunks)
        .into_par_iter()
        .map(|c| {
            let mut h = [0usize; NB];
            for i in chunk(c) {
                h[digit(key_of(i))] += 1;
            }
            h
        })
        .collect();
    let mut buf = vec![0u64; n];
    let mut slots: Vec<[std::slice::IterMut<'_, u64>; NB]> = (0..nchunks)
        .map(|_| std::array::from_fn(|_| Default::default()))
        .collect();
    let mut totals = vec![0usize; NB];
    {
        let mut rest: &mut [u64] = &mut buf;
        for d in 0..NB {
            for c in 0..nchunks {
                let (a, b) = std::mem::take(&mut rest).split_at_mut(hists[c][d]);
                slots[c][d] = a.iter_mut();
                rest = b;
                totals[d] += hists[c][d];
            }
        }
        slots.par_iter_mut().enumerate().for_each(|(c, s)| {
            for i in chunk(c) {
                let k = key_of(i);
                // The counting pass sized every slot for exactly its keys.
                if let Some(x) = s[digit(k)].next() {
                    *x = k;
                }
            }
        });
    }
    split(&mut buf, &totals)
        .into_par_iter()
        .for_each_init(Scratch::default, |s, b| sort_bucket(b, lo, shift, s));
    buf
}

/// Buffers that [`lsd`] reuses from one bucket to the next on a thread (allocating and zeroing
/// them for each of a few hundred buckets cost a fifth of a small cloud's sort).
#[derive(Default)]
struct Scratch {
    keys: Vec<u64>,
    hist: Vec<u32>,
    off: Vec<usize>,
}

/// `v` cut into consecutive slices of the given lengths (which sum to at most its length).
fn split<'a>(mut v: &'a mut [u64], lens: &[usize]) -> Vec<&'a mut [u64]> {
    let mut parts = Vec::with_capacity(lens.len());
    for &l in lens {
        let (a, b) = std::mem::take(&mut v).split_at_mut(l);
        parts.push(a);
        v = b;
    }
    parts
}

/// Sorts one bucket by bits `lo..hi`, stable: by [`lsd`], after splitting it by its top eight
/// varying bits (in parallel, recursively) while it is larger than a few L2 caches. A cloud
/// with one far outlier puts almost every point in a handful of top-digit buckets; without
/// the split those sorted slowly (out of cache) and on one thread each.
fn sort_bucket(v: &mut [u64], lo: u32, hi: u32, scratch: &mut Scratch) {
    const BIG: usize = 1 << 17;
    if v.len() <= BIG || hi <= lo {
        lsd(v, lo, hi, scratch);
        return;
    }
    let (or, and) = v.iter().fold((0u64, u64::MAX), |(o, a), &x| (o | x, a & x));
    let below_hi = if hi >= 64 { u64::MAX } else { (1u64 << hi) - 1 };
    let varying = (or ^ and) & below_hi & !((1u64 << lo) - 1);
    if varying == 0 {
        return;
    }
    let hi = 64 - varying.leading_zeros();
    let top = 8.min(hi - lo);
    let shift = hi - top;
    let nb = 1usize << top;
    let digit = |x: u64| ((x >> shift) as usize) & (nb - 1);
    let mut counts = vec![0usize; nb];
    for &x in v.iter() {
        counts[digit(x)] += 1;
    }
    let mut off = vec![0usize; nb];
    let mut acc = 0;
    for (o, &c) in off.iter_mut().zip(&counts) {
        *o = acc;
        acc += c;
    }
    let mut buf = vec![0u64; v.len()];
    for &x in v.iter() {
        let d = digit(x);
        buf[off[d]] = x;
        off[d] += 1;
    }
    split(&mut buf, &counts)
        .into_par_iter()
        .for_each_init(Scratch::default, |s, p| sort_bucket(p, lo, shift, s));
    v.copy_from_slice(&buf);
}

/// The widest digit, bits (2^11 counters a pass stay in L1).
const D: u32 = 11;

/// Stable LSD radix sort of a slice by bits `lo..hi`, constant digits skipped. The digit is
/// as wide as the slice is long, up to [`D`] bits: a few hundred keys (a bucket of a sparse
/// cloud) sort in 8-bit digits instead of clearing and summing 2^11 counters a pass, which
/// cost 5x the keys themselves.
fn lsd(v: &mut [u64], lo: u32, hi: u32, scratch: &mut Scratch) {
    if v.len() < 2 || hi <= lo {
        return;
    }
    let width = hi - lo;
    let field = if width >= 64 {
        u64::MAX
    } else {
        (1u64 << width) - 1
    };
    let mask = |x: u64| (x >> lo) & field;
    if v.len() <= 32 {
        // Insertion sort: stable, no counters at all.
        for i in 1..v.len() {
            let x = v[i];
            let k = mask(x);
            let mut j = i;
            while j > 0 && mask(v[j - 1]) > k {
                v[j] = v[j - 1];
                j -= 1;
            }
            v[j] = x;
        }
        return;
    }
    // As few passes as the widest digit allows, the bits shared evenly among them (16 bits
    // sort as 8 + 8, not 10 + 6: each pass sums all its counters).
    let passes = (hi - lo).div_ceil(bits_for(v.len() as u128).clamp(4, D));
    let d = (hi - lo).div_ceil(passes);
    let b = 1usize << d;
    let passes = passes as usize;
    let Scratch { keys, hist, off } = scratch;
    hist.clear();
    hist.resize(passes * b, 0);
    // One tight loop a pass: a slice this size is in L1 or L2, and an inner loop over the
    // passes cost five times the increments.
    for (p, h) in hist.chunks_exact_mut(b).enumerate() {
        let shift = lo + p as u32 * d;
        for &x in v.iter() {
            h[((x >> shift) as usize) & (b - 1)] += 1;
        }
    }
    if keys.len() < v.len() {
        keys.resize(v.len(), 0);
    }
    let buf = &mut keys[..v.len()];
    let mut in_buf = false;
    off.clear();
    off.resize(b, 0);
    for p in 0..passes {
        let h = &hist[p * b..(p + 1) * b];
        if h.contains(&(v.len() as u32)) {
            continue; // every value has the same digit here
        }
        let mut acc = 0;
        for (o, &c) in off.iter_mut().zip(h) {
            *o = acc;
            acc += c as usize;
        }
        let shift = lo + p as u32 * d;
        let (src, dst): (&[u64], &mut [u64]) = if in_buf {
            (&*buf, &mut *v)
        } else {
            (&*v, &mut *buf)
        };
        for &x in src {
            let k = ((x >> shift) as usize) & (b - 1);
            dst[off[k]] = x;
            off[k] += 1;
        }
        in_buf = !in_buf;
    }
    if in_buf {
        v.copy_from_slice(buf);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn radix_sort_matches_std() {
        let mut s = 12345u64;
        let mut v: Vec<u64> = (0..50_000)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                s & ((1 << 40) - 1)
            })
            .collect();
        let got = sorted_keys(v.len(), |i| v[i], 0, 40);
        v.sort_unstable();
        assert_eq!(got, v);
    }

    #[test]
    fn range_sort_keeps_low_bits_order() {
        let mut v: Vec<u64> = (0..20_000u64)
            .map(|i| ((i * 7919 % 1000) << 16) | i)
            .collect();
        let got = sorted_keys(v.len(), |i| v[i], 16, 26);
        v.sort_unstable();
        assert_eq!(got, v);
    }

    #[test]
    fn floor_matches_std() {
        for v in [
            0.0f32, -0.0, 0.5, -0.5, 1.0, -1.0, 2.999, -2.999, 1e10, -1e10, 123456.7, -0.000001,
            8388607.5, -8388609.0,
        ] {
            assert_eq!(floor_i64(v), v.floor() as i64, "{v}");
        }
    }

    #[test]
    fn floor_biased_matches_std_below_its_bound() {
        let mut s = 7u64;
        let edge = [
            0.0f32,
            -0.0,
            0.5,
            -0.5,
            1.0,
            -1.0,
            2.5,
            -2.5,
            3.5,
            -3.5,
            1e-30,
            -1e-30,
            0.999_999_9,
            -0.999_999_9,
            4_194_302.5,
            -4_194_302.5,
            4_194_302.9,
            -4_194_302.9,
            2_097_152.2,
        ];
        let random = (0..200_000).map(|_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            // Magnitudes from 2^-20 to 2^22, either sign.
            let m =
                f32::from_bits(((s >> 40) as u32 & 0x7f_ffff) | ((107 + (s % 42) as u32) << 23));
            if s & 1 == 1 { -m } else { m }
        });
        for v in edge.into_iter().chain(random) {
            if v.abs() < SMALL {
                assert_eq!(floor_biased(v) as i64 - (1 << 22), v.floor() as i64, "{v}");
            }
        }
    }

    #[test]
    fn sorted_keys_matches_std_and_is_stable() {
        let n = 300_000usize;
        let key = |i: usize| (((i as u64).wrapping_mul(2654435761) % 5000) << 20) | i as u64;
        let mut want: Vec<u64> = (0..n).map(key).collect();
        want.sort_unstable();
        assert_eq!(sorted_keys(n, key, 20, 33), want);
        assert_eq!(
            sorted_keys(1000, key, 20, 33),
            want.iter()
                .copied()
                .filter(|&k| ((k & 0xfffff) as usize) < 1000)
                .collect::<Vec<_>>()
        );
    }

    /// Slices of every size class (insertion sort, narrow and full-width digits) sort stably
    /// by bits `lo..hi`, the bits outside that range left as a tiebreak in input order.
    #[test]
    fn lsd_is_a_stable_sort_by_its_bit_range_at_every_length() {
        let mut s = 99u64;
        for len in [0usize, 1, 2, 5, 31, 32, 33, 100, 400, 1500, 5000] {
            for (lo, hi) in [(0u32, 9u32), (7, 30), (20, 61)] {
                let v: Vec<u64> = (0..len)
                    .map(|_| {
                        s ^= s << 13;
                        s ^= s >> 7;
                        s ^= s << 17;
                        s
                    })
                    .collect();
                let field = |x: u64| (x >> lo) & ((1u64 << (hi - lo)) - 1);
                // Keys below 2^hi, as every caller's are.
                let v: Vec<u64> = v.iter().map(|&x| x & ((1u64 << hi) - 1)).collect();
                let mut want = v.clone();
                want.sort_by_key(|&x| field(x)); // stable
                let mut got = v.clone();
                lsd(&mut got, lo, hi, &mut Scratch::default());
                assert_eq!(got, want, "len {len}, bits {lo}..{hi}");
            }
        }
    }

    /// A skewed distribution (almost every key in one top-digit bucket, as a far outlier makes)
    /// goes through the recursive split and still sorts stably.
    #[test]
    fn sorted_keys_splits_a_skewed_bucket_and_stays_stable() {
        let n = 400_000usize;
        let key = |i: usize| {
            let cell = if i == 7 {
                (1u64 << 30) - 1
            } else {
                (i as u64).wrapping_mul(2654435761) % 90_000
            };
            (cell << 20) | i as u64
        };
        let mut want: Vec<u64> = (0..n).map(key).collect();
        want.sort_unstable();
        assert_eq!(sorted_keys(n, key, 20, 50), want);
    }

    #[test]
    fn bits() {
        assert_eq!(bits_for(1), 0);
        assert_eq!(bits_for(2), 1);
        assert_eq!(bits_for(1024), 10);
        assert_eq!(bits_for(1025), 11);
    }
}
