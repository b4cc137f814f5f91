//! Seeded random streams, split the way separate processes hold them.
//!
//! A run has one seed. From it we derive, with SplitMix64, one independent PCG stream per
//! module (its action choices) and one for the world (turn order, asynchronous clocks), so
//! that the in-process engine and the distributed swarm draw exactly the same numbers: a
//! module's stream depends only on the run seed and the module id, wherever it lives.
//!
//! Every draw the model makes goes through the functions here (not through `rand`'s
//! distributions, whose algorithms may change between versions), so results stay portable.

pub use rand_core::RngCore;
pub use rand_pcg::Pcg64Mcg;

/// Which stream of a run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stream {
    /// The world's stream: turn order in synchronous rounds, clocks in asynchronous mode.
    World,
    /// Module `id`'s stream: its action choices.
    Module(u32),
    /// Auxiliary streams (experiment conditions, run seeds of a sweep).
    Aux(u64),
}

fn splitmix64(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The generator of `stream` in the run seeded with `seed`.
pub fn stream(seed: u64, stream: Stream) -> Pcg64Mcg {
    let tag: u64 = match stream {
        Stream::World => 0x5752_4C44_0000_0000,
        Stream::Module(id) => 0x4D4F_4400_0000_0000 | u64::from(id),
        Stream::Aux(k) => 0x4155_5800_0000_0000 ^ k,
    };
    let mut s = seed ^ splitmix64(&mut tag.clone());
    let lo = splitmix64(&mut s);
    let hi = splitmix64(&mut s);
    Pcg64Mcg::new((u128::from(hi) << 64) | u128::from(lo) | 1)
}

/// A uniform integer in `0..n` (n > 0), by Lemire's multiply-and-reject method.
#[inline]
pub fn below<R: RngCore + ?Sized>(rng: &mut R, n: u32) -> u32 {
    debug_assert!(n > 0);
    let n64 = u64::from(n);
    let threshold = (u32::MAX - n + 1) % n; // 2^32 mod n
    loop {
        let m = u64::from(rng.next_u32()) * n64;
        if (m as u32) >= threshold {
            return (m >> 32) as u32;
        }
    }
}

/// A uniform float in [0, 1) with 53 random bits.
#[inline]
pub fn unit<R: RngCore + ?Sized>(rng: &mut R) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// Shuffles `items` in place (Fisher-Yates, drawing with [`below`]).
pub fn shuffle<R: RngCore + ?Sized, T>(rng: &mut R, items: &mut [T]) {
    for i in (1..items.len()).rev() {
        let j = below(rng, (i + 1) as u32) as usize;
        items.swap(i, j);
    }
}

/// An exponential waiting time with the given mean.
pub fn exponential<R: RngCore + ?Sized>(rng: &mut R, mean: f64) -> f64 {
    -mean * (1.0 - unit(rng)).ln()
}

/// A generator's full state as bytes (for checkpoints), and back.
pub fn save_state(rng: &Pcg64Mcg) -> Vec<u8> {
    bincode::serde::encode_to_vec(rng, state_codec()).unwrap_or_default()
}

/// Fixed-width encoding: a saved state is always exactly [`STATE_BYTES`] long.
fn state_codec() -> impl bincode::config::Config {
    bincode::config::standard().with_fixed_int_encoding()
}

/// Length of a saved generator state.
pub const STATE_BYTES: usize = 16;

/// Restores a generator saved with [`save_state`]; `None` if the bytes are not one.
pub fn load_state(bytes: &[u8]) -> Option<Pcg64Mcg> {
    if bytes.len() != STATE_BYTES {
        return None;
    }
    bincode::serde::decode_from_slice(bytes, state_codec())
        .ok()
        .map(|(r, _)| r)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let a: Vec<u64> = (0..4)
            .map(|_| 0)
            .scan(stream(7, Stream::Module(3)), |r, _: u64| Some(r.next_u64()))
            .collect();
        let b: Vec<u64> = (0..4)
            .map(|_| 0)
            .scan(stream(7, Stream::Module(3)), |r, _: u64| Some(r.next_u64()))
            .collect();
        assert_eq!(a, b);
        let mut c = stream(7, Stream::Module(4));
        let mut w = stream(7, Stream::World);
        let mut d = stream(8, Stream::Module(3));
        assert_ne!(a[0], c.next_u64());
        assert_ne!(a[0], w.next_u64());
        assert_ne!(a[0], d.next_u64());
    }

    #[test]
    fn below_is_in_range_and_roughly_uniform() {
        let mut r = stream(1, Stream::World);
        let mut hist = [0u32; 7];
        for _ in 0..70_000 {
            hist[below(&mut r, 7) as usize] += 1;
        }
        for h in hist {
            assert!((9_000..11_000).contains(&h), "{hist:?}");
        }
    }

    #[test]
    fn shuffle_is_a_permutation() {
        let mut r = stream(2, Stream::World);
        let mut v: Vec<u32> = (0..50).collect();
        shuffle(&mut r, &mut v);
        let mut s = v.clone();
        s.sort();
        assert_eq!(s, (0..50).collect::<Vec<_>>());
        assert_ne!(v, s);
    }

    #[test]
    fn state_round_trips() {
        let mut r = stream(3, Stream::World);
        r.next_u64();
        let saved = save_state(&r);
        let mut back = load_state(&saved).expect("state decodes");
        assert_eq!(r.next_u64(), back.next_u64());
        assert_eq!(saved.len(), STATE_BYTES);
        assert!(load_state(&[1, 2]).is_none());
    }
}
