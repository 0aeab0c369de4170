//! The embedded default codebook is what its documented command makes, bit for bit.

use gestured::assets::{default_encoder, GLOVE22_CODEBOOK};
use gestured::core::config::Preset;
use gestured::core::encoder::Encoder;
use gestured::core::recording::Recording;
use gestured::core::vq::LbgOptions;

#[test]
fn embedded_codebook_regenerates_bit_for_bit() {
    let corpus = gestured::glove::synth::corpus(4, 8, 1);
    let refs: Vec<&Recording> = corpus.iter().map(|(_, r)| r).collect();
    let (e, _) = Encoder::fit(
        &Preset::Default.config().preprocess,
        &refs,
        &LbgOptions::default(),
        |_, _| {},
    )
    .unwrap();
    let json = serde_json::to_string_pretty(&e).unwrap() + "\n";
    assert!(
        json == GLOVE22_CODEBOOK,
        "run: gestured codebook --emulated -o src/assets/glove22.codebook.json"
    );
    assert_eq!(default_encoder().channels(), 22);
}
