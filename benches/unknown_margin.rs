//! How well the unknown decision separates takes of taught gestures from takes of gestures
//! never taught, for a range of margins: the measurement behind the default's
//! `unknown_margin`. The emulated glove's 14 letters (4 performers x 8 takes) through the
//! embedded default codebook; in each of 4 rounds a different quarter of the letters is
//! left untaught and the others are taught k takes each.
//!
//! Run: `cargo bench --bench unknown_margin` (k = 1 and 2), or `-- --codebook FILE` to
//! measure another codebook file (its preprocessing) with the default's models.

use std::sync::Arc;

use gestured::core::bank::{best_index, Bank, Example, Origin};
use gestured::core::config::Preset;
use gestured::core::encoder::Encoder;
use gestured::core::hmm::Observations;

mod common;

/// Per tested take, the best gesture's fit gap (`Gesture::fit_gap`, what the bank
/// compares with the margin), split by whether the take's letter was taught.
struct Probe {
    taught: Vec<f64>,
    untaught: Vec<f64>,
    wrong: usize,
}

fn probe(encoder: &Encoder, takes: &[(String, Observations)], letters: &[String], k: usize) -> Probe {
    let config = Preset::Default.config();
    let mut out = Probe {
        taught: Vec::new(),
        untaught: Vec::new(),
        wrong: 0,
    };
    for round in 0..4 {
        let mut bank = Bank::for_encoder(config.model.clone(), config.decision, encoder)
            .expect("the default model config is valid");
        let is_taught = |c: usize| (c + round) % 4 != 0;
        let mut used = Vec::new();
        for letter in letters
            .iter()
            .enumerate()
            .filter(|&(c, _)| is_taught(c))
            .map(|(_, l)| l)
        {
            let of_letter: Vec<usize> = (0..takes.len()).filter(|&i| &takes[i].0 == letter).collect();
            for i in 0..k {
                let t = of_letter[(round * 7 + i) % of_letter.len()];
                let example = Example::new(takes[t].1.clone(), None, Origin::Imported, 0);
                bank.learn(letter, example).expect("a valid example");
                used.push(t);
            }
        }
        for (letter, o) in takes
            .iter()
            .enumerate()
            .filter(|(t, _)| !used.contains(t))
            .map(|(_, x)| x)
        {
            let lls = bank.log_likelihoods(o);
            let scores = bank.scores(o, &lls);
            let best = best_index(&scores).expect("a taught gesture");
            let g = &bank.gestures()[best];
            let margin = g.fit_gap(o, lls[best], bank.fit_streams());
            let c = letters.iter().position(|l| l == letter).expect("a known letter");
            if !is_taught(c) {
                out.untaught.push(margin);
            } else if &g.name == letter {
                out.taught.push(margin);
            } else {
                out.wrong += 1;
            }
        }
    }
    out
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let encoder = match args.iter().position(|a| a == "--codebook") {
        Some(i) => {
            let path = args.get(i + 1).expect("--codebook FILE");
            let text = std::fs::read_to_string(path).expect("a readable codebook file");
            serde_json::from_str(&text).expect("a valid codebook file")
        }
        None => gestured::assets::default_encoder(),
    };
    let encoder = Arc::new(encoder);
    let takes: Vec<(String, Observations)> = gestured::glove::synth::corpus(4, 8, 1)
        .into_iter()
        .map(|(letter, rec)| (letter, encoder.encode(&rec)))
        .collect();
    let mut letters: Vec<String> = takes.iter().map(|(l, _)| l.clone()).collect();
    letters.sort();
    letters.dedup();
    let margins = [1.2, 1.3, 1.4, 1.5, 1.6, 1.7, 1.8, 2.0, 2.5];
    println!("unknown margin (nats per symbol) against: taught takes asked about | untaught takes accepted");
    for k in [1, 2] {
        let mut p = probe(&encoder, &takes, &letters, k);
        p.taught.sort_by(f64::total_cmp);
        p.untaught.sort_by(f64::total_cmp);
        println!(
            "k = {k}: {} taught takes ({} misclassified, not counted), {} untaught; \
             margin of taught p5 {:.2}, of untaught p95 {:.2}",
            p.taught.len(),
            p.wrong,
            p.untaught.len(),
            common::percentile(&p.taught, 0.05),
            common::percentile(&p.untaught, 0.95)
        );
        for m in margins {
            let asked = p.taught.iter().filter(|&&x| x < -m).count() as f64 / p.taught.len() as f64;
            let accepted = p.untaught.iter().filter(|&&x| x >= -m).count() as f64 / p.untaught.len() as f64;
            println!("  {m:.1}: {:5.1}% | {:5.1}%", 100.0 * asked, 100.0 * accepted);
        }
    }
}
