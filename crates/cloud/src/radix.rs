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
        lsd(&mut v, lo, hi);
        return v;
    }
    let top = 8.min(hi - lo);
    let shift = hi - top;
    let nb = 1usize << top;
    let digit = |x: u64| ((x >> shift) as usize) & (nb - 1);
    let nchunks = n.div_ceil(CH);
    let chunk = |c: usize| c * CH..((c + 1) * CH).min(n);
    let hists: Vec<Vec<usize>> = (0..nchunks)
        .into_par_iter()
        .map(|c| {
            let mut h = vec![0usize; nb];
            for i in chunk(c) {
                h[digit(key_of(i))] += 1;
            }
            h
        })
        .collect();
    let mut buf = vec![0u64; n];
    let mut slots: Vec<Vec<&mut [u64]>> = (0..nchunks).map(|_| Vec::with_capacity(nb)).collect();
    let mut totals = vec![0usize; nb];
    {
        let mut rest: &mut [u64] = &mut buf;
        for d in 0..nb {
            for c in 0..nchunks {
                let (a, b) = std::mem::take(&mut rest).split_at_mut(hists[c][d]);
                slots[c].push(a);
                rest = b;
                totals[d] += hists[c][d];
            }
        }
        slots.into_par_iter().enumerate().for_each(|(c, mut s)| {
            let mut cur = vec![0usize; nb];
            for i in chunk(c) {
                let k = key_of(i);
                let d = digit(k);
                s[d][cur[d]] = k;
                cur[d] += 1;
            }
        });
    }
    let mut buckets: Vec<&mut [u64]> = Vec::with_capacity(nb);
    let mut rest: &mut [u64] = &mut buf;
    for &t in &totals {
        let (a, b) = std::mem::take(&mut rest).split_at_mut(t);
        buckets.push(a);
        rest = b;
    }
    buckets.into_par_iter().for_each(|b| lsd(b, lo, shift));
    buf
}

const D: u32 = 11;

/// Stable LSD radix sort of a slice by bits `lo..hi`, 11-bit digits, constant digits skipped.
fn lsd(v: &mut [u64], lo: u32, hi: u32) {
    const B: usize = 1 << D;
    let passes = hi.saturating_sub(lo).div_ceil(D) as usize;
    if v.len() < 2 || passes == 0 {
        return;
    }
    let mut hist = vec![[0usize; B]; passes];
    for &x in v.iter() {
        for (p, h) in hist.iter_mut().enumerate() {
            h[((x >> (lo + p as u32 * D)) as usize) & (B - 1)] += 1;
        }
    }
    let mut buf = vec![0u64; v.len()];
    let mut in_buf = false;
    for (p, h) in hist.iter().enumerate() {
        if h.contains(&v.len()) {
            continue; // every value has the same digit here
        }
        let mut off = [0usize; B];
        let mut acc = 0;
        for d in 0..B {
            off[d] = acc;
            acc += h[d];
        }
        let shift = lo + p as u32 * D;
        let (src, dst): (&[u64], &mut [u64]) = if in_buf {
            (&buf, &mut *v)
        } else {
            (&*v, &mut buf)
        };
        for &x in src {
            let d = ((x >> shift) as usize) & (B - 1);
            dst[off[d]] = x;
            off[d] += 1;
        }
        in_buf = !in_buf;
    }
    if in_buf {
        v.copy_from_slice(&buf);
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

    #[test]
    fn bits() {
        assert_eq!(bits_for(1), 0);
        assert_eq!(bits_for(2), 1);
        assert_eq!(bits_for(1024), 10);
        assert_eq!(bits_for(1025), 11);
    }
}
