use super::*;

/// Symbols of the test alphabet: 0-2 are gesture "up", 3-5 gesture "across"; what is no
/// gesture is their pieces in another order.
const K: usize = 6;

/// A 3-state left-to-right model, each state emitting its symbol with probability 0.9 and
/// each other symbol with 0.02; ends in its last state.
fn model(symbols: [usize; 3]) -> DiscreteHmm {
    let b: Vec<Vec<f64>> = symbols
        .iter()
        .map(|&s| (0..K).map(|k| if k == s { 0.9 } else { 0.02 }).collect())
        .collect();
    let json = serde_json::json!({
        "topology": {"states": 3, "max_jump": 1, "end_states": 1},
        "a": [[0.5, 0.5, 0.0], [0.0, 0.5, 0.5], [0.0, 0.0, 1.0]],
        "pi": [1.0, 0.0, 0.0],
        "b": [b],
    });
    serde_json::from_value(json).expect("valid model")
}

fn spotter(length: usize, config: SpotConfig) -> Spotter {
    let (up, across) = (model([0, 1, 2]), model([3, 4, 5]));
    let target = |hmm| Target {
        hmm,
        lengths: (length, length),
    };
    Spotter::new(&[target(&up), target(&across)], config)
}

fn spot_all(symbols: &[Symbol], length: usize, config: SpotConfig) -> Vec<Spot> {
    let mut s = spotter(length, config);
    let mut out: Vec<Spot> = symbols.iter().flat_map(|&k| s.push(&[k])).collect();
    out.extend(s.finish());
    out
}

#[test]
fn gestures_back_to_back_are_spotted_with_their_bounds() {
    //           noise  up (2-6)       across (7-11)     noise
    let stream = [5, 3, 0, 0, 1, 1, 2, 3, 3, 4, 4, 5, 2, 0, 5, 1];
    let spots = spot_all(&stream, 5, SpotConfig::default());
    let found: Vec<(usize, u64, u64)> = spots.iter().map(|s| (s.gesture, s.start, s.end)).collect();
    assert_eq!(found, [(0, 2, 6), (1, 7, 11)], "{spots:?}");
    assert!(spots.iter().all(|s| s.margin > 0.0));
}

#[test]
fn a_gesture_is_reported_after_the_delay_not_before() {
    let stream = [5, 0, 0, 1, 1, 2, 4, 3, 4, 3, 4, 3];
    let mut s = spotter(5, SpotConfig::default());
    let at: Vec<(usize, Vec<Spot>)> = stream
        .iter()
        .enumerate()
        .map(|(t, &k)| (t, s.push(&[k])))
        .filter(|(_, spots)| !spots.is_empty())
        .collect();
    assert_eq!(at.len(), 1, "{at:?}");
    let (t, spots) = &at[0];
    assert_eq!((spots[0].start, spots[0].end), (1, 5));
    assert_eq!(*t as u64, spots[0].end + SpotConfig::default().delay as u64);
}

#[test]
fn pieces_in_the_wrong_order_are_rejected() {
    // "up" backwards, then "across" with its middle missing, then pieces of both.
    let stream = [2, 2, 1, 1, 0, 0, 3, 3, 5, 5, 4, 0, 2, 5, 1, 3];
    let spots = spot_all(&stream, 5, SpotConfig::default());
    assert!(spots.is_empty(), "{spots:?}");
}

#[test]
fn segments_outside_the_length_bounds_are_not_reported() {
    // "up" in 3 steps where its examples took 6.
    let fast = [5, 3, 0, 1, 2, 4, 3, 5, 4, 3];
    let strict = SpotConfig {
        min_length: 0.75,
        ..SpotConfig::default()
    };
    assert!(spot_all(&fast, 6, strict).is_empty());
    // Half of the shortest example is the default's bound: 3 steps pass it.
    let found = spot_all(&fast, 6, SpotConfig::default());
    assert_eq!(found.iter().map(|s| (s.start, s.end)).collect::<Vec<_>>(), [(2, 4)]);
}

#[test]
fn a_higher_margin_asks_for_more_evidence() {
    let stream = [5, 0, 0, 1, 1, 2, 4, 3, 4, 3, 4, 3];
    assert_eq!(spot_all(&stream, 5, SpotConfig::default()).len(), 1);
    let strict = SpotConfig {
        min_margin: 1e3,
        ..SpotConfig::default()
    };
    assert!(spot_all(&stream, 5, strict).is_empty());
}
