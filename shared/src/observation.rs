//! The observation models of model.md section 3.

use serde::{Deserialize, Serialize};

/// How a module sees its neighbourhood.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum ObservationModel {
    /// 8 neighbours, module or not: bit i set when neighbour i (N=0 .. NW=7) is a module.
    Moore2,
    /// 8 neighbours, empty / module / obstacle: base-3 digit i = 0, 1, 2.
    Moore3,
    /// 4 face neighbours, module or not: bits N=0, E=1, S=2, W=3.
    #[cfg_attr(feature = "clap", value(name = "vonneumann"))]
    VonNeumann,
}

impl ObservationModel {
    /// Number of distinct observations.
    pub const fn count(self) -> usize {
        match self {
            ObservationModel::Moore2 => 256,
            ObservationModel::Moore3 => 6561,
            ObservationModel::VonNeumann => 16,
        }
    }

    pub const fn name(self) -> &'static str {
        match self {
            ObservationModel::Moore2 => "moore2",
            ObservationModel::Moore3 => "moore3",
            ObservationModel::VonNeumann => "vonneumann",
        }
    }

    pub fn parse(s: &str) -> Option<Self> {
        match s.to_ascii_lowercase().as_str() {
            "moore2" => Some(Self::Moore2),
            "moore3" => Some(Self::Moore3),
            "vonneumann" | "von-neumann" => Some(Self::VonNeumann),
            _ => None,
        }
    }

    /// Stable numeric tag used in binary files and on the wire.
    pub const fn tag(self) -> u8 {
        match self {
            ObservationModel::Moore2 => 1,
            ObservationModel::Moore3 => 2,
            ObservationModel::VonNeumann => 3,
        }
    }

    pub fn from_tag(t: u8) -> Option<Self> {
        match t {
            1 => Some(Self::Moore2),
            2 => Some(Self::Moore3),
            3 => Some(Self::VonNeumann),
            _ => None,
        }
    }
}

/// What one neighbour cell holds, as an observation sees it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Seen {
    Empty,
    Module,
    Obstacle,
}

/// Decodes observation `o` of `model` into the 8 Moore neighbours (N..NW). Von Neumann
/// observations fill only the four face directions; the corners read `Empty`.
pub fn decode(model: ObservationModel, o: u32) -> [Seen; 8] {
    let mut out = [Seen::Empty; 8];
    match model {
        ObservationModel::Moore2 => {
            for (i, s) in out.iter_mut().enumerate() {
                if o >> i & 1 == 1 {
                    *s = Seen::Module;
                }
            }
        }
        ObservationModel::Moore3 => {
            let mut v = o;
            for s in out.iter_mut() {
                *s = match v % 3 {
                    0 => Seen::Empty,
                    1 => Seen::Module,
                    _ => Seen::Obstacle,
                };
                v /= 3;
            }
        }
        ObservationModel::VonNeumann => {
            for k in 0..4 {
                if o >> k & 1 == 1 {
                    out[2 * k] = Seen::Module;
                }
            }
        }
    }
    out
}

/// Encodes the 8 Moore neighbours (N..NW) into an observation of `model`.
pub fn encode(model: ObservationModel, cells: &[Seen; 8]) -> u32 {
    match model {
        ObservationModel::Moore2 => cells
            .iter()
            .enumerate()
            .map(|(i, s)| u32::from(*s == Seen::Module) << i)
            .sum(),
        ObservationModel::Moore3 => cells.iter().rev().fold(0, |acc, s| {
            acc * 3
                + match s {
                    Seen::Empty => 0,
                    Seen::Module => 1,
                    Seen::Obstacle => 2,
                }
        }),
        ObservationModel::VonNeumann => (0..4)
            .map(|k| u32::from(cells[2 * k] == Seen::Module) << k)
            .sum(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_match_the_seeds() {
        assert_eq!(ObservationModel::Moore2.count() * 9, 2304);
        assert_eq!(ObservationModel::Moore3.count() * 9, 59049);
        assert_eq!(ObservationModel::VonNeumann.count(), 16);
    }

    #[test]
    fn decode_encode_round_trip_every_observation() {
        for m in [
            ObservationModel::Moore2,
            ObservationModel::Moore3,
            ObservationModel::VonNeumann,
        ] {
            for o in 0..m.count() as u32 {
                assert_eq!(encode(m, &decode(m, o)), o, "{m:?} {o}");
            }
            assert_eq!(ObservationModel::from_tag(m.tag()), Some(m));
            assert_eq!(ObservationModel::parse(m.name()), Some(m));
        }
    }

    #[test]
    fn known_encodings() {
        let mut c = [Seen::Empty; 8];
        c[0] = Seen::Module; // N
        c[2] = Seen::Obstacle; // E
        assert_eq!(encode(ObservationModel::Moore2, &c), 1);
        assert_eq!(encode(ObservationModel::Moore3, &c), 1 + 2 * 9);
        c[6] = Seen::Module; // W
        assert_eq!(encode(ObservationModel::VonNeumann, &c), 1 | 1 << 3);
    }
}
