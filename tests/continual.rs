//! Learning from certain recognitions, undo, example removal and the switches, over real
//! TCP against a server on a port-0 listener, as a labelling client uses them.

mod common;

use std::path::Path;

use common::{letter_stream, send_readings, Client, TestServer};
use gestured::core::bank::LearningConfig;
use gestured::server::ServerConfig;
use serde_json::{json, Value};

fn server_config(bank: &Path, learning: LearningConfig) -> ServerConfig {
    let mut config = ServerConfig::new(bank.to_path_buf());
    config.recognizer.learning = learning;
    config
}

/// Streams one take of `letter` on "glove-1" and returns the classified push and the next seq.
async fn perform(glove: &mut Client, user: &mut Client, letter: &str, take: u64, seq: u64) -> (Value, u64) {
    // Readings come at about 100 Hz, so this is after the last one sent.
    let t0 = seq as f64 * 20.0 + 5_000.0;
    let seq = send_readings(glove, "glove-1", &letter_stream(letter, 1, take, t0), seq).await;
    (user.recv_type("classified").await, seq)
}

/// Teaches `letter` as `name` from one take; returns the next seq.
async fn teach(glove: &mut Client, user: &mut Client, letter: &str, name: &str, take: u64, seq: u64) -> u64 {
    let (classified, seq) = perform(glove, user, letter, take, seq).await;
    let qid = classified["qid"]
        .as_str()
        .expect("a query for a new gesture")
        .to_string();
    let r = user.call(json!({"type":"new","qid":qid,"label":name}), "n").await;
    assert_eq!(r["type"], "ok", "{r}");
    assert_eq!(user.recv_type("learned").await["origin"], "named");
    seq
}

/// A fresh server with "halt" (the letter L) and "go" (Y) taught from one take each.
struct Taught {
    dir: tempfile::TempDir,
    server: TestServer,
    glove: Client,
    user: Client,
    seq: u64,
}

async fn two_gestures() -> Taught {
    two_gestures_learning(LearningConfig::default()).await
}

/// [`two_gestures`] on a server with these learning settings.
async fn two_gestures_learning(learning: LearningConfig) -> Taught {
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start_with(server_config(dir.path(), learning)).await;
    let (mut glove, _) = Client::connect(server.addr).await;
    let (mut user, _) = Client::connect(server.addr).await;
    let seq = teach(&mut glove, &mut user, "L", "halt", 10, 0).await;
    let seq = teach(&mut glove, &mut user, "Y", "go", 20, seq).await;
    Taught {
        dir,
        server,
        glove,
        user,
        seq,
    }
}

/// [`two_gestures`], then another take of L recognised as halt (and learned from); returns
/// them with halt as `show` gave it before that take.
async fn halt_recognised_again() -> (Taught, Value) {
    let mut t = two_gestures().await;
    let halt = show(&mut t.user, "halt").await;
    let (classified, seq) = perform(&mut t.glove, &mut t.user, "L", 11, t.seq).await;
    assert_eq!(classified["gesture"], "halt", "{classified}");
    t.seq = seq;
    (t, halt)
}

/// Undoes the newest recognition and checks which gesture it was and what was restored.
async fn undo_restores(c: &mut Client, gesture: &str, restored: &str) {
    let r = c.call(json!({"type":"undo"}), "undo").await;
    assert_eq!(
        (&r["gesture"], &r["restored"]),
        (&json!(gesture), &json!(restored)),
        "{r}"
    );
}

async fn show(c: &mut Client, name: &str) -> Value {
    let r = c.call(json!({"type":"show","gesture":name}), "s").await;
    assert_eq!(r["type"], "ok", "{r}");
    r
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_certain_recognition_adds_an_example_that_survives_a_restart_and_undo_restores_the_model() {
    let Taught {
        dir,
        server,
        mut glove,
        mut user,
        seq,
    } = two_gestures().await;
    let before = show(&mut user, "halt").await;
    assert_eq!(before["examples"].as_array().unwrap().len(), 1);

    let (classified, seq) = perform(&mut glove, &mut user, "L", 11, seq).await;
    assert_eq!(classified["decision"], "certain", "{classified}");
    let learned = user.recv_type("learned").await;
    assert_eq!(learned["origin"], "auto", "{learned}");
    assert_eq!(learned["gesture"], "halt");
    assert_eq!(learned["examples"], 2);
    let after = show(&mut user, "halt").await;
    assert_eq!(after["examples"][1]["origin"], "auto");
    assert_eq!(after["examples"][1]["id"], learned["example"]);
    assert_ne!(after["model"], before["model"]);

    // A restart keeps the auto-added example, its origin and id, and the model.
    server.stop().await;
    let server = TestServer::start(dir.path()).await;
    let (mut user, _) = Client::connect(server.addr).await;
    let (mut glove, _) = Client::connect(server.addr).await;
    let restarted = show(&mut user, "halt").await;
    assert_eq!(restarted["examples"], after["examples"]);
    assert_eq!(restarted["model"], after["model"]);

    // After the restart, another certain recognition; undo takes it back exactly.
    let (classified, _) = perform(&mut glove, &mut user, "L", 12, seq).await;
    assert_eq!(classified["decision"], "certain", "{classified}");
    user.recv_type("learned").await;
    let r = user.call(json!({"type":"undo","stream":"glove-1"}), "u").await;
    assert_eq!(r["type"], "ok", "{r}");
    assert_eq!(r["restored"], "exact", "{r}");
    assert_eq!(show(&mut user, "halt").await["model"], after["model"]);
    assert_eq!(show(&mut user, "halt").await["examples"], after["examples"]);
    // The undo log does not survive a restart: nothing older is left to undo.
    let r = user.call(json!({"type":"undo"}), "u2").await;
    assert_eq!(r["code"], "nothing_to_undo", "{r}");
    server.stop().await;

    // And the undo was durable.
    let server = TestServer::start(dir.path()).await;
    let (mut user, _) = Client::connect(server.addr).await;
    assert_eq!(show(&mut user, "halt").await["model"], after["model"]);
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn undo_with_a_label_moves_the_example_and_examples_can_be_removed() {
    let (t, halt) = halt_recognised_again().await;
    let (server, mut user) = (t.server, t.user);
    // The user says it was really "go".
    let r = user.call(json!({"type":"undo","label":"go"}), "u").await;
    assert_eq!(r["type"], "ok", "{r}");
    assert_eq!(r["moved_to"]["gesture"], "go", "{r}");
    assert_eq!(show(&mut user, "halt").await["model"], halt["model"]);
    let go = show(&mut user, "go").await;
    let examples = go["examples"].as_array().unwrap();
    assert_eq!(examples.len(), 2);
    assert_eq!(examples[1]["origin"], "corrected");
    // Remove it again by id; the last example cannot be removed.
    let id = examples[1]["id"].clone();
    let r = user
        .call(json!({"type":"remove_example","gesture":"go","example":id}), "r")
        .await;
    assert_eq!(r["examples"], 1, "{r}");
    let first = examples[0]["id"].clone();
    let r = user
        .call(json!({"type":"remove_example","gesture":"go","example":first}), "r2")
        .await;
    assert_eq!(r["code"], "bad_value", "{r}");
    let r = user
        .call(json!({"type":"remove_example","gesture":"go","example":999}), "r3")
        .await;
    assert_eq!(r["code"], "bad_value", "{r}");
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn undo_with_new_names_a_gesture_that_was_taken_for_a_known_one() {
    let (t, halt) = halt_recognised_again().await;
    let (server, mut user) = (t.server, t.user);
    // Refused before anything is undone: a name that exists, an action without new, new
    // without a name or with one no gesture may have.
    let r = user.call(json!({"type":"undo","label":"go","new":true}), "u1").await;
    assert_eq!(r["code"], "exists", "{r}");
    let r = user
        .call(json!({"type":"undo","label":"go","action":{"command":"x"}}), "u2")
        .await;
    assert_eq!(r["code"], "bad_value", "{r}");
    let r = user.call(json!({"type":"undo","new":true}), "u3").await;
    assert_eq!(r["code"], "bad_value", "{r}");
    let r = user.call(json!({"type":"undo","label":"","new":true}), "u3b").await;
    assert_eq!(r["code"], "bad_label", "{r}");
    // The user says it was a gesture the bank does not know yet.
    let r = user
        .call(
            json!({"type":"undo","stream":"glove-1","label":"wave","new":true,"action":{"command":"wave-back"}}),
            "u4",
        )
        .await;
    // The refusals took nothing back: this undo still finds the recognition of halt.
    assert_eq!(r["type"], "ok", "{r}");
    assert_eq!(r["gesture"], "halt", "{r}");
    assert_eq!(r["moved_to"]["gesture"], "wave", "{r}");
    assert_eq!(show(&mut user, "halt").await["model"], halt["model"]);
    let wave = show(&mut user, "wave").await;
    assert_eq!(wave["examples"].as_array().unwrap().len(), 1, "{wave}");
    assert_eq!(wave["examples"][0]["origin"], "named", "{wave}");
    assert_eq!(wave["action"]["command"], "wave-back", "{wave}");
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn auto_learning_can_be_switched_off_per_gesture_and_for_the_bank() {
    // The switches alone: the admission gate could refuse the recognition of go.
    let Taught {
        dir: _dir,
        server,
        mut glove,
        mut user,
        seq,
    } = two_gestures_learning(LearningConfig {
        admit_margin: None,
        ..LearningConfig::default()
    })
    .await;
    let r = user
        .call(json!({"type":"auto_learn","gesture":"halt","on":false}), "a")
        .await;
    assert_eq!(r["effective"], false, "{r}");
    let (classified, seq) = perform(&mut glove, &mut user, "L", 11, seq).await;
    assert_eq!(classified["decision"], "certain", "{classified}");
    assert_eq!(show(&mut user, "halt").await["examples"].as_array().unwrap().len(), 1);
    assert_eq!(show(&mut user, "halt").await["auto_learn"], false);
    // "go" still learns, until the bank's switch is off.
    // One example is not always enough for certainty (a few percent of takes are asked
    // about); the switch is what is tested here, so perform until one is certain.
    let mut seq = seq;
    for take in 21.. {
        let (classified, next) = perform(&mut glove, &mut user, "Y", take, seq).await;
        seq = next;
        if classified["decision"] == "certain" {
            break;
        }
        assert!(take < 25, "no certain recognition of go in 5 takes: {classified}");
    }
    assert_eq!(user.recv_type("learned").await["gesture"], "go");
    let r = user.call(json!({"type":"auto_learn","on":false}), "b").await;
    assert_eq!(r["type"], "ok", "{r}");
    let stats = user.call(json!({"type":"stats"}), "st").await;
    assert_eq!(stats["auto_learn"], false);
    assert_eq!(stats["auto_learned"], 1);
    // Undo takes back the newest first: go's auto-added example, then the recognition of
    // halt, which added nothing and so changes nothing.
    let r = user.call(json!({"type":"undo"}), "u").await;
    assert_eq!((&r["gesture"], &r["restored"]), (&json!("go"), &json!("exact")), "{r}");
    undo_restores(&mut user, "halt", "nothing").await;
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_recognition_the_admission_gate_refuses_changes_nothing_and_is_counted() {
    // A margin of 0: a take must fit the model of halt's one example as well as that
    // example itself does, which a new take (almost) never does.
    let learning = LearningConfig {
        admit_margin: Some(0.0),
        ..LearningConfig::default()
    };
    let Taught {
        dir,
        server,
        mut glove,
        mut user,
        seq,
    } = two_gestures_learning(learning).await;
    let before = show(&mut user, "halt").await;
    let (classified, _) = perform(&mut glove, &mut user, "L", 11, seq).await;
    assert_eq!(classified["decision"], "certain", "{classified}");
    // `show` waits for every earlier recognition to be learned (or refused).
    let after = show(&mut user, "halt").await;
    assert_eq!(after["examples"], before["examples"]);
    assert_eq!(after["model"], before["model"]);
    let stats = user.call(json!({"type":"stats"}), "st").await;
    assert_eq!(
        (&stats["auto_refused"], &stats["auto_learned"]),
        (&json!(1), &json!(0)),
        "{stats}"
    );
    assert_eq!(stats["admit_margin"], 0.0);
    assert!(
        user.pending().iter().all(|m| m["type"] != "learned"),
        "nothing learned, nothing pushed: {:?}",
        user.pending()
    );
    undo_restores(&mut user, "halt", "nothing").await;
    server.stop().await;
    // Nothing was journaled: a restart finds halt as it was.
    let server = TestServer::start_with(server_config(dir.path(), learning)).await;
    let (mut user, _) = Client::connect(server.addr).await;
    let restarted = show(&mut user, "halt").await;
    assert_eq!(restarted["examples"], before["examples"]);
    assert_eq!(restarted["model"], before["model"]);
    server.stop().await;
}
