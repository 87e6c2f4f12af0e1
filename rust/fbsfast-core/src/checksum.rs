//! HDF5's Fletcher-32 checksum (`H5_checksum_fletcher32`, the
//! `H5Z_FILTER_FLETCHER32` filter), so that a reader that takes a chunk's
//! bytes straight from the file can verify it as HDF5 would.
//!
//! HDF5's definition: the data as big-endian 16-bit words `w_k`
//! (`k = 0 … n−1`; an odd trailing byte is the word `byte << 8`),
//! `sum1 = Σ w_k`, `sum2 = Σ (n − k) w_k`, each folded into 16 bits by
//! `s = (s & 0xffff) + (s >> 16)` (ones' complement: a non-zero sum
//! divisible by 65535 ends as `0xffff`, never 0; only all-zero data gives
//! 0), result `sum2 << 16 | sum1`. HDF5 folds every 360 words; the fold
//! keeps the residue mod 65535, so the lanes below sum in any order and fold
//! when they must and reach the same bits.
//!
//! The filter stores the checksum after the chunk's data, little-endian;
//! on reading HDF5 also accepts the checksum with the bytes of each 16-bit
//! half swapped (files of HDF5 before 1.6.3): [`fletcher32_matches`].

/// Words summed per lane before the lane sums are folded: `b` (the
/// weighted sum) stays below 2³² (65534·(1 + R) + 65535·R(R + 1)/2 < 2³²).
const ROWS: usize = 256;
/// Lanes: 16 words (32 bytes) a row, so that the loop vectorises.
const LANES: usize = 16;
const M: u64 = 65535;

/// HDF5's Fletcher-32 of `data` (`H5_checksum_fletcher32`).
pub fn fletcher32(data: &[u8]) -> u32 {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: AVX2 is present (checked just above).
            return unsafe { fletcher32_avx2(data) };
        }
    }
    fletcher32_lanes(data)
}

/// Whether `stored` (the 4 bytes after a chunk, little-endian) is the
/// checksum of `data` as HDF5's filter accepts it: the checksum itself or
/// that of HDF5 before 1.6.3 (the bytes of each 16-bit half swapped).
pub fn fletcher32_matches(data: &[u8], stored: u32) -> bool {
    let f = fletcher32(data);
    let reversed = ((f & 0x00ff_00ff) << 8) | ((f >> 8) & 0x00ff_00ff);
    stored == f || stored == reversed
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn fletcher32_avx2(data: &[u8]) -> u32 {
    fletcher32_lanes(data)
}

/// The lane form: row `i` of 16 words adds `w` to lane sums `a` and then `a`
/// to `b`, so that `b_l = Σ_i (rows − i) w_{16 i + l}`; then
/// `sum2 = Σ_l (16 b_l − l a_l)` over the whole rows, and the words left
/// (fewer than 16, and an odd byte) are added one by one as HDF5 does.
#[inline(always)]
fn fletcher32_lanes(data: &[u8]) -> u32 {
    let row_bytes = 2 * LANES;
    let rows = data.len() / row_bytes;
    let (body, tail) = data.split_at(rows * row_bytes);
    let mut a = [0u32; LANES];
    let mut b = [0u32; LANES];
    let mut any = [0u16; LANES]; // all-zero data is the one case whose sums stay 0 (below)
    for block in body.chunks(ROWS * row_bytes) {
        for row in block.chunks_exact(row_bytes) {
            for l in 0..LANES {
                let w = u16::from_be_bytes([row[2 * l], row[2 * l + 1]]);
                any[l] |= w;
                let w = u32::from(w);
                a[l] += w;
                b[l] += a[l];
            }
        }
        for l in 0..LANES {
            a[l] %= M as u32;
            b[l] %= M as u32;
        }
    }
    let (mut s1, mut s2) = (0u64, 0u64);
    for l in 0..LANES {
        s1 += u64::from(a[l]);
        s2 += LANES as u64 * u64::from(b[l]) + (l as u64) * (M - u64::from(a[l]));
    }
    s1 %= M;
    s2 %= M;
    let mut words = tail.chunks_exact(2);
    for w in &mut words {
        s1 = (s1 + u64::from(u16::from_be_bytes([w[0], w[1]]))) % M;
        s2 = (s2 + s1) % M;
    }
    if let [odd] = words.remainder() {
        s1 = (s1 + (u64::from(*odd) << 8)) % M;
        s2 = (s2 + s1) % M;
    }
    let nonzero = any.iter().any(|&w| w != 0) || tail.iter().any(|&x| x != 0);
    if nonzero {
        // HDF5's fold leaves a non-zero sum as 1 … 0xffff
        if s1 == 0 {
            s1 = M;
        }
        if s2 == 0 {
            s2 = M;
        }
    }
    ((s2 as u32) << 16) | s1 as u32
}

#[cfg(test)]
mod tests {
    use super::*;

    /// HDF5's loop, transcribed (H5checksum.c): the reference.
    fn hdf5_fletcher32(data: &[u8]) -> u32 {
        let mut len = data.len() / 2;
        let (mut sum1, mut sum2) = (0u32, 0u32);
        let mut p = 0;
        while len > 0 {
            let tlen = len.min(360);
            len -= tlen;
            for _ in 0..tlen {
                sum1 += (u32::from(data[p]) << 8) | u32::from(data[p + 1]);
                p += 2;
                sum2 += sum1;
            }
            sum1 = (sum1 & 0xffff) + (sum1 >> 16);
            sum2 = (sum2 & 0xffff) + (sum2 >> 16);
        }
        if data.len() % 2 == 1 {
            sum1 += u32::from(data[p]) << 8;
            sum2 += sum1;
            sum1 = (sum1 & 0xffff) + (sum1 >> 16);
            sum2 = (sum2 & 0xffff) + (sum2 >> 16);
        }
        sum1 = (sum1 & 0xffff) + (sum1 >> 16);
        sum2 = (sum2 & 0xffff) + (sum2 >> 16);
        (sum2 << 16) | sum1
    }

    fn bytes(n: usize, seed: u64) -> Vec<u8> {
        let mut s = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
        (0..n)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                (s >> 24) as u8
            })
            .collect()
    }

    #[test]
    fn equals_hdf5_on_every_length_and_content() {
        for n in (1..200).chain([511, 512, 513, 8191, 8192, 8193, 65_536 + 33, 1 << 20]) {
            for seed in 0..3 {
                let d = bytes(n, seed + n as u64);
                assert_eq!(fletcher32(&d), hdf5_fletcher32(&d), "random, {n} bytes");
                assert_eq!(
                    fletcher32_lanes(&d),
                    hdf5_fletcher32(&d),
                    "lanes, {n} bytes"
                );
            }
            // the extremes: all 0xff (sums divisible by 65535: 0xffff, not 0), all zero, one set byte
            let ff = vec![0xffu8; n];
            assert_eq!(fletcher32(&ff), hdf5_fletcher32(&ff), "0xff, {n} bytes");
            let mut z = vec![0u8; n];
            assert_eq!(fletcher32(&z), hdf5_fletcher32(&z), "zero, {n} bytes");
            z[n - 1] = 1;
            assert_eq!(
                fletcher32(&z),
                hdf5_fletcher32(&z),
                "last byte 1, {n} bytes"
            );
        }
    }

    #[test]
    fn known_values() {
        // 0x0102 0x0304: sum1 = 0x0406, sum2 = 0x0102 + 0x0406 = 0x0508
        assert_eq!(fletcher32(&[1, 2, 3, 4]), 0x0508_0406);
        // an odd byte is the high byte of a last word
        assert_eq!(fletcher32(&[1, 2, 3]), 0x0504_0402);
        assert_eq!(fletcher32(&[0xff, 0xff]), 0xffff_ffff);
        assert_eq!(fletcher32(&[]), 0);
    }

    #[test]
    fn matches_the_checksum_and_the_old_byte_swapped_one() {
        let d = bytes(1000, 7);
        let f = fletcher32(&d);
        assert!(fletcher32_matches(&d, f));
        let swapped = u32::from_le_bytes({
            let c = f.to_le_bytes();
            [c[1], c[0], c[3], c[2]]
        });
        assert!(fletcher32_matches(&d, swapped));
        assert!(!fletcher32_matches(&d, f ^ 1));
        let mut bad = d.clone();
        bad[500] ^= 0x10;
        assert!(!fletcher32_matches(&bad, f));
    }
}
