//! LZF (liblzf) compression, as used by PCD's `binary_compressed` encoding.

/// Decompresses `input` into exactly `expected_len` bytes, or says why it cannot.
pub(crate) fn decompress(input: &[u8], expected_len: usize) -> Result<Vec<u8>, String> {
    let mut out: Vec<u8> = Vec::with_capacity(expected_len);
    let mut ip = 0usize;
    while ip < input.len() {
        let ctrl = input[ip] as usize;
        ip += 1;
        if ctrl < 32 {
            let run = ctrl + 1;
            let end = ip + run;
            if end > input.len() {
                return Err(format!(
                    "LZF literal run of {run} bytes at offset {} runs past the end of the data",
                    ip - 1
                ));
            }
            if out.len() + run > expected_len {
                return Err(format!(
                    "LZF data expands past the declared size {expected_len}"
                ));
            }
            out.extend_from_slice(&input[ip..end]);
            ip = end;
        } else {
            let mut len = ctrl >> 5;
            if len == 7 {
                let Some(&b) = input.get(ip) else {
                    return Err("LZF back-reference truncated".into());
                };
                len += b as usize;
                ip += 1;
            }
            let Some(&lo) = input.get(ip) else {
                return Err("LZF back-reference truncated".into());
            };
            ip += 1;
            let offset = ((ctrl & 0x1f) << 8) + lo as usize + 1;
            len += 2;
            if offset > out.len() {
                return Err(format!(
                    "LZF back-reference {offset} bytes behind reaches before the start of the output"
                ));
            }
            if out.len() + len > expected_len {
                return Err(format!(
                    "LZF data expands past the declared size {expected_len}"
                ));
            }
            let start = out.len() - offset;
            for k in 0..len {
                let b = out[start + k];
                out.push(b);
            }
        }
    }
    if out.len() != expected_len {
        return Err(format!(
            "LZF data decompressed to {} bytes, the header declares {expected_len}",
            out.len()
        ));
    }
    Ok(out)
}

const HLOG: u32 = 14;
const MAX_LIT: usize = 32;
const MAX_OFF: usize = 1 << 13;
const MAX_REF: usize = (1 << 8) + (1 << 3); // 264

/// Compresses `input` in liblzf's format (readable by PCL and Open3D).
pub(crate) fn compress(input: &[u8]) -> Vec<u8> {
    let n = input.len();
    let mut out = Vec::with_capacity(n / 2 + 16);
    let mut htab = vec![usize::MAX; 1 << HLOG];
    let mut lit_start = 0usize;
    let mut ip = 0usize;
    let flush = |out: &mut Vec<u8>, from: usize, to: usize| {
        let mut s = from;
        while s < to {
            let run = (to - s).min(MAX_LIT);
            out.push((run - 1) as u8);
            out.extend_from_slice(&input[s..s + run]);
            s += run;
        }
    };
    let hash = |i: usize| -> usize {
        let v = (input[i] as u32) << 16 | (input[i + 1] as u32) << 8 | input[i + 2] as u32;
        (v.wrapping_mul(2654435761) >> (32 - HLOG)) as usize
    };
    while ip + 2 < n {
        let h = hash(ip);
        let r = htab[h];
        htab[h] = ip;
        if r != usize::MAX && ip - r <= MAX_OFF && input[r..r + 3] == input[ip..ip + 3] {
            let maxlen = MAX_REF.min(n - ip);
            let mut len = 3;
            while len < maxlen && input[r + len] == input[ip + len] {
                len += 1;
            }
            flush(&mut out, lit_start, ip);
            let off = ip - r - 1;
            let l = len - 2;
            if l < 7 {
                out.push(((off >> 8) as u8) | ((l as u8) << 5));
            } else {
                out.push(((off >> 8) as u8) | (7 << 5));
                out.push((l - 7) as u8);
            }
            out.push((off & 0xff) as u8);
            ip += len;
            lit_start = ip;
        } else {
            ip += 1;
        }
    }
    flush(&mut out, lit_start, n);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_various() {
        let mut data: Vec<u8> = (0..100_000u32)
            .flat_map(|i| ((i / 7) as f32).to_le_bytes())
            .collect();
        data.extend(std::iter::repeat_n(0u8, 5000));
        data.extend((0..3000u32).map(|i| (i.wrapping_mul(2654435761) >> 24) as u8));
        for d in [&data[..], &data[..1], &data[..0], &data[..3], &data[..300]] {
            let c = compress(d);
            assert_eq!(decompress(&c, d.len()).as_deref(), Ok(d));
        }
    }

    #[test]
    fn truncated_and_lying_sizes_are_errors() {
        let data: Vec<u8> = (0..10_000u32).map(|i| (i % 13) as u8).collect();
        let c = compress(&data);
        assert!(decompress(&c[..c.len() - 1], data.len()).is_err());
        assert!(decompress(&c, data.len() + 1).is_err());
        assert!(decompress(&c, data.len() - 1).is_err());
        assert!(decompress(&[0x20, 0x05], 10).is_err()); // reference before start
    }
}
