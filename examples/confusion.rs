use gestured::core::{bank::*, config::Config, encoder::Encoder, vq::LbgOptions};
use std::sync::Arc;
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let data = gestured::dataset::load(std::path::Path::new(&a[1])).unwrap();
    let cfg: Config = serde_json::from_str(&std::fs::read_to_string(&a[2]).unwrap()).unwrap();
    let k: usize = a[3].parse().unwrap();
    let p = gestured::eval::Protocol {
        ks: vec![k],
        repeats: 1,
        ..Default::default()
    };
    let split = &gestured::eval::splits(&data, &p).unwrap()[0];
    let train: Vec<_> = split
        .train
        .iter()
        .flatten()
        .map(|&i| &data.takes[i].recording)
        .collect();
    let (enc, _) = Encoder::fit(&cfg.preprocess, &train, &LbgOptions::default(), |_, _| {}).unwrap();
    let enc = Arc::new(enc);
    let d: Vec<&[f64]> = (0..enc.streams().len()).map(|s| enc.codeword_distances(s)).collect();
    let mut bank = Bank::new(cfg.model.clone(), cfg.decision, &enc.alphabet(), &d).unwrap();
    for r in 0..k {
        for (c, t) in split.train.iter().enumerate() {
            bank.learn(
                &format!("c{c}"),
                Example {
                    symbols: enc.encode(&data.takes[t[r]].recording),
                    recording: None,
                    origin: Origin::Imported,
                    added_ms: 0,
                },
            )
            .unwrap();
        }
    }
    let n = split.train.len();
    let mut conf = vec![vec![0; n]; n];
    let mut train_ok = 0;
    let mut train_n = 0;
    for (c, t) in split.train.iter().enumerate() {
        for &i in t {
            let b = bank.classify(&enc.encode(&data.takes[i].recording)).best().unwrap();
            train_ok += (b == c) as usize;
            train_n += 1;
        }
    }
    for (c, t) in split.test.iter().enumerate() {
        for &i in t {
            let b = bank.classify(&enc.encode(&data.takes[i].recording)).best().unwrap();
            conf[c][b] += 1;
        }
    }
    println!("train acc {}/{}", train_ok, train_n);
    for (c, row) in conf.iter().enumerate() {
        println!("{c}: {:?}  states={}", row, bank.gestures()[c].hmm.n());
    }
}
