//! The continual-learning experiment (`gestured continual`) on a real recorded data set:
//! what it offers the bank is what it says it offers. Skips, saying so, where
//! ../shared/data is absent.

mod common;

use gestured::core::config::Preset;
use gestured::eval::continual::{run, Options, Report};

/// The experiment on CagliariMidAir3D (26 letters, 13-14 takes each: small, and the
/// recogniser makes mistakes of its own there).
fn cagliari(options: Options) -> Option<Report> {
    let data = common::shared_data("CagliariMidAir3D")?;
    Some(run(&data, &Preset::Default.config(), &options).expect("the experiment runs"))
}

#[test]
fn the_experiment_offers_the_errors_it_says_and_the_gate_refuses_within_them() {
    let options = |wrong, natural| Options {
        test_per_class: 5,
        wrong,
        natural,
        ..Options::default()
    };
    let Some(all_wrong) = cagliari(options(1.0, false)) else {
        return;
    };
    let right = cagliari(options(0.0, false)).unwrap();
    let natural = cagliari(options(0.0, true)).unwrap();
    for (report, what) in [(&all_wrong, "all wrong"), (&right, "none wrong"), (&natural, "natural")] {
        let [answers, auto @ ..] = &report.arms[..] else {
            panic!("four arms")
        };
        assert_eq!(answers.auto_offered, 0, "{what}: answers only learns nothing itself");
        for arm in auto {
            assert!(arm.auto_offered > 0, "{what}: {} offered nothing", arm.arm.name);
            let expected = match what {
                "all wrong" => arm.auto_offered,
                "none wrong" => 0,
                _ => arm.natural_wrong,
            };
            assert_eq!(arm.auto_wrong, expected, "{what}: {}", arm.arm.name);
            assert!(arm.refused_wrong <= arm.refused && arm.refused <= arm.auto_offered);
            if !arm.arm.gate {
                assert_eq!(arm.refused, 0, "{what}: {} has no gate", arm.arm.name);
            }
        }
    }
    // The recogniser's own mistakes are there to be learned only when asked for.
    assert!(natural.arms[1].natural_wrong > 0, "{:?}", natural.arms[1]);
    // Every example wrong: the gate refuses some (they are another class's takes).
    assert!(all_wrong.arms[3].refused > 0, "{:?}", all_wrong.arms[3]);
}
