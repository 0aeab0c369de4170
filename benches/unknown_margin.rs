//! How well the unknown decision separates takes of taught gestures from takes of gestures
//! never taught, for a range of margins: the measurement behind the default's
//! `unknown_margin`. The emulated glove's 14 letters (4 performers x 8 takes) through the
//! embedded default codebook; in each of 4 rounds a different quarter of the letters is
//! left untaught and the others are taught k takes each.
//!
//! Run: `cargo bench --bench unknown_margin` (k = 1 and 2; `-- --k 1,4` for others), or
//! `-- --codebook FILE` to measure another codebook file (its preprocessing) with the
//! default's models, or `-- --data DIR` for a recorded data set in the layout of `gestured
//! eval` (each round's codebook fitted on its training takes).

use std::sync::Arc;

use gestured::core::bank::{best_index, Bank, Example, Origin};
use gestured::core::config::Preset;
use gestured::core::encoder::Encoder;
use gestured::core::hmm::Observations;
use gestured::core::recording::Recording;

mod common;

/// Per tested take, split by whether the take's class was taught: the best gesture's fit
/// gap (`Gesture::fit_gap`, what the bank compares with the margin), and beside it a
/// cohort-normalised statistic the bank does not use, the best score's lead over the
/// other gestures' mean score, per symbol.
#[derive(Default)]
struct Probe {
    taught: Vec<f64>,
    untaught: Vec<f64>,
    taught_lead: Vec<f64>,
    untaught_lead: Vec<f64>,
    wrong: usize,
}

/// Whether class `c` is taught in `round`: every round leaves a different quarter out.
fn is_taught(c: usize, round: usize) -> bool {
    !(c + round).is_multiple_of(ROUNDS)
}

const ROUNDS: usize = 4;

/// The takes each taught class is taught in `round`: k of them, a different run each round.
fn training_takes(classes: &[String], takes: &[String], k: usize, round: usize) -> Vec<usize> {
    let mut used = Vec::new();
    let taught = classes.iter().enumerate().filter(|&(c, _)| is_taught(c, round));
    for class in taught.map(|(_, class)| class) {
        let of_class: Vec<usize> = (0..takes.len()).filter(|&i| &takes[i] == class).collect();
        used.extend((0..k).map(|i| of_class[(round * 7 + i) % of_class.len()]));
    }
    used
}

/// One round: the taught classes learn their `used` takes; every other take is tested.
fn probe_round(
    encoder: &Encoder,
    takes: &[(String, Observations)],
    classes: &[String],
    used: &[usize],
    round: usize,
    out: &mut Probe,
) {
    let config = Preset::Default.config();
    let mut bank =
        Bank::for_encoder(config.model.clone(), config.decision, encoder).expect("the default model config is valid");
    for &t in used {
        let example = Example::new(takes[t].1.clone(), None, Origin::Imported, 0);
        bank.learn(&takes[t].0, example).expect("a valid example");
    }
    for (class, o) in takes
        .iter()
        .enumerate()
        .filter(|(t, _)| !used.contains(t))
        .map(|(_, x)| x)
    {
        let lls = bank.log_likelihoods(o);
        let scores = bank.scores(o, &lls);
        let best = best_index(&scores).expect("a taught gesture");
        let g = &bank.gestures()[best];
        let margin = g.fit_gap(o, bank.fit_streams());
        let others = (scores.iter().sum::<f64>() - scores[best]) / (scores.len() - 1).max(1) as f64;
        let lead = (scores[best] - others) / o.len() as f64;
        let c = classes.iter().position(|l| l == class).expect("a known class");
        if !is_taught(c, round) {
            out.untaught.push(margin);
            out.untaught_lead.push(lead);
        } else if &g.name == class {
            out.taught.push(margin);
            out.taught_lead.push(lead);
        } else {
            out.wrong += 1;
        }
    }
}

/// The emulated glove's takes through one codebook (the embedded one, or `--codebook`).
fn emulated(k: usize, encoder: &Arc<Encoder>) -> Probe {
    let takes: Vec<(String, Observations)> = gestured::glove::synth::corpus(4, 8, 1)
        .into_iter()
        .map(|(letter, rec)| (letter, encoder.encode(&rec)))
        .collect();
    let names: Vec<String> = takes.iter().map(|(l, _)| l.clone()).collect();
    let classes = sorted_classes(&names);
    let mut p = Probe::default();
    for round in 0..ROUNDS {
        let used = training_takes(&classes, &names, k, round);
        probe_round(encoder, &takes, &classes, &used, round, &mut p);
    }
    p
}

/// A recorded data set: each round's codebook is fitted on that round's training takes
/// only, as `gestured eval` fits each split's.
fn recorded(k: usize, data: &gestured::dataset::Dataset) -> Probe {
    let names: Vec<String> = data.takes.iter().map(|t| t.class.clone()).collect();
    let classes = sorted_classes(&names);
    let config = Preset::Default.config();
    let mut p = Probe::default();
    for round in 0..ROUNDS {
        let used = training_takes(&classes, &names, k, round);
        let train: Vec<&Recording> = used.iter().map(|&t| &data.takes[t].recording).collect();
        let (encoder, _) = gestured::eval::fit_encoder_and_bank(&config, &train).expect("a codebook");
        let takes: Vec<(String, Observations)> = data
            .takes
            .iter()
            .map(|t| (t.class.clone(), encoder.encode(&t.recording)))
            .collect();
        probe_round(&encoder, &takes, &classes, &used, round, &mut p);
    }
    p
}

fn sorted_classes(names: &[String]) -> Vec<String> {
    let mut classes = names.to_vec();
    classes.sort();
    classes.dedup();
    classes
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let value = |flag: &str| {
        args.iter()
            .position(|a| a == flag)
            .map(|i| args.get(i + 1).expect("a value"))
    };
    let data = value("--data").map(|dir| gestured::dataset::load(std::path::Path::new(dir)).expect("a data set"));
    let encoder = Arc::new(match value("--codebook") {
        Some(path) => {
            let text = std::fs::read_to_string(path).expect("a readable codebook file");
            serde_json::from_str(&text).expect("a valid codebook file")
        }
        None => gestured::assets::default_encoder(),
    });
    let ks: Vec<usize> = value("--k").map_or(vec![1, 2], |v| {
        v.split(',').map(|k| k.parse().expect("--k K,K,...")).collect()
    });
    let margins = [1.0, 1.2, 1.3, 1.4, 1.5, 1.6, 1.7, 1.8, 2.0, 2.5, 3.0];
    match &data {
        Some(d) => println!(
            "{}: a quarter of the classes untaught in each of {ROUNDS} rounds",
            d.name
        ),
        None => println!("the emulated glove's 14 letters: a quarter untaught in each of {ROUNDS} rounds"),
    }
    println!("unknown margin (nats per symbol) against: taught takes asked about | untaught takes accepted");
    for k in ks {
        let mut p = match &data {
            Some(d) => recorded(k, d),
            None => emulated(k, &encoder),
        };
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
        for (name, taught, untaught) in [
            ("fit gap", &p.taught, &p.untaught),
            ("lead over the mean", &p.taught_lead, &p.untaught_lead),
        ] {
            let mut untaught = untaught.clone();
            untaught.sort_by(f64::total_cmp);
            let row: Vec<String> = [0.2, 0.1, 0.05, 0.01]
                .iter()
                .map(|&accepted| {
                    let threshold = common::percentile(&untaught, 1.0 - accepted);
                    let asked = taught.iter().filter(|&&x| x < threshold).count() as f64 / taught.len() as f64;
                    format!("{:.0}% accepted, {:.1}% asked", 100.0 * accepted, 100.0 * asked)
                })
                .collect();
            println!("  thresholds on the {name}: {}", row.join("; "));
        }
        for m in margins {
            let asked = p.taught.iter().filter(|&&x| x < -m).count() as f64 / p.taught.len() as f64;
            let accepted = p.untaught.iter().filter(|&&x| x >= -m).count() as f64 / p.untaught.len() as f64;
            println!("  {m:.1}: {:5.1}% | {:5.1}%", 100.0 * asked, 100.0 * accepted);
        }
    }
}
