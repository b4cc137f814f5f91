//! The lattice file decoder on hostile input: never a panic, only an error naming the file.

use proptest::prelude::*;

proptest! {
    #![proptest_config(ProptestConfig::with_cases(500))]

    #[test]
    fn lattice_parser_never_panics(text in "[#X.\n\r a?]{0,160}") {
        if let Err(e) = world::parse_lattice(&text, "fuzz.txt") {
            prop_assert!(e.to_string().contains("fuzz.txt"), "{}", e);
        }
    }

    #[test]
    fn lattice_parser_never_panics_on_any_bytes(bytes in prop::collection::vec(any::<u8>(), 0..200)) {
        let text = String::from_utf8_lossy(&bytes);
        let _ = world::parse_lattice(&text, "bytes.txt");
    }
}
