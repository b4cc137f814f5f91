//! Every decoder of files of this crate on hostile input: never a panic, only an error
//! (policy files, run configurations). Messages are covered in `messages/mod.rs`.

use proptest::prelude::*;
use shared::config::RunConfig;
use shared::policy_file::{PolicyFile, Representation};
use shared::ObservationModel;

fn sample_policy() -> Vec<u8> {
    PolicyFile {
        observation: ObservationModel::VonNeumann,
        actions: 9,
        representation: Representation::Table,
        params: (0..16 * 9).map(|i| f64::from(i) * 0.01).collect(),
        beta: 0.5,
        note: "decoder test".into(),
    }
    .to_bytes()
}

#[test]
fn a_valid_policy_file_round_trips() {
    let b = sample_policy();
    assert!(PolicyFile::from_bytes(&b, "p").is_ok());
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(500))]

    #[test]
    fn policy_decoder_never_panics_on_garbage(bytes in prop::collection::vec(any::<u8>(), 0..400)) {
        let _ = PolicyFile::from_bytes(&bytes, "garbage");
    }

    #[test]
    fn policy_decoder_refuses_every_damaged_file(at in 0usize..2000, flip in 1u8..=255, cut in 0usize..2000) {
        let good = sample_policy();
        let mut b = good.clone();
        let i = at % b.len();
        b[i] ^= flip;
        prop_assert!(PolicyFile::from_bytes(&b, "flipped").is_err(), "a flipped byte at {} was accepted", i);
        let c = cut % good.len();
        prop_assert!(PolicyFile::from_bytes(&good[..c], "cut").is_err());
    }

    #[test]
    fn config_decoder_never_panics(text in "[a-z_=\\[\\]\". 0-9\n]{0,200}") {
        let _ = RunConfig::from_toml(&text, "fuzz.toml");
    }

    #[test]
    fn config_decoder_never_panics_on_mutated_configs(at in 0usize..5000, c in any::<char>()) {
        let mut text = RunConfig::default().to_toml();
        let i = at % text.len().max(1);
        if text.is_char_boundary(i) {
            text.insert(i, c);
        }
        let _ = RunConfig::from_toml(&text, "mutated.toml");
    }
}
