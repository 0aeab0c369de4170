//! What spotting costs per reading (`serve --spotting`): the embedded codebook, a bank taught
//! 14 or 100 gestures from the emulated glove (each gesture one letter of one performer, two
//! takes), and a fluid performance of 60 letters at 100 Hz through `core::spot::Spotter`.
//! Reports the mean time per reading and per evaluation (every 100 ms of stream time), and
//! the share of one core that one stream at 100 Hz costs.
//!
//! Run: `cargo bench --bench spotting`.

use std::sync::Arc;
use std::time::Instant;

use gestured::core::bank::{Bank, Example, Origin};
use gestured::core::config::Preset;
use gestured::core::spot::{SpotConfig, Spotter};
use gestured::glove::hand::{Performer, LETTERS};
use gestured::glove::synth::{self, Sampling};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn main() {
    let encoder = Arc::new(gestured::assets::default_encoder());
    let config = Preset::Default.config();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let people: Vec<Performer> = (0..8).map(|_| Performer::random(&mut rng)).collect();
    let letters: Vec<&str> = (0..60).map(|i| LETTERS[i % LETTERS.len()]).collect();
    let (stream, _) = synth::fluid(&letters, 5, &people[0], Sampling::default(), &mut rng);
    for gestures in [14, 100] {
        let mut bank = Bank::for_encoder(config.model.clone(), config.decision, &encoder).expect("bank");
        let mut pre = encoder.preprocessor();
        for g in 0..gestures {
            let (letter, who) = (LETTERS[g % LETTERS.len()], &people[g / LETTERS.len()]);
            for _ in 0..2 {
                let r = synth::perform(letter, who, Sampling::default(), &mut rng);
                let example = Example::new(pre.encode(&r), Some(r), Origin::Imported, 0);
                bank.learn(&format!("{letter}{}", g / LETTERS.len()), example)
                    .expect("learn");
            }
        }
        let mut spotter = Spotter::new(&encoder, SpotConfig::default());
        let start = Instant::now();
        let mut found = 0;
        for (t, v) in stream.readings() {
            found += spotter.push(&bank, t, v).len();
        }
        let elapsed = start.elapsed().as_secs_f64();
        let readings = stream.len() as f64;
        let evaluations = stream.duration_ms() / SpotConfig::default().every_ms;
        println!(
            "{gestures:>3} gestures: {:.1} µs per reading, {:.2} ms per evaluation, {:.1}% of a core per 100 Hz stream ({found} found in {:.0} s of stream)",
            elapsed / readings * 1e6,
            elapsed / evaluations * 1e3,
            elapsed / (stream.duration_ms() / 1e3) * 100.0,
            stream.duration_ms() / 1e3
        );
    }
}
