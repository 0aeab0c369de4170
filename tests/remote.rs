//! The library's client (`gestured::remote`) against a real server over TCP: every request
//! kind answered, and decoded, in the reply type protocol gives it; pushes in order; an
//! error reply as a refusal with its code.

mod common;

use std::time::Duration;

use common::{letter_stream, TestServer};
use gestured::core::bank::{Action, Decision, Origin, Segmentation};
use gestured::protocol::reply::{
    AutoLearnSet, CodebookInfo, Ended, ExampleReadings, Listing, Named, Queued, Removed, Restored, Retrained,
    Segmentations, Shown, Started, Stats, Subscribed, Taught, Undone,
};
use gestured::protocol::{ErrorCode, Message, Pong, ReadingItem, Request, Role, SegmentationChoice, Topic};
use gestured::remote::{Client, ClientError, Hello};

fn gesture(letter: &str, take: u64) -> Request {
    let readings = letter_stream(letter, 1, take, 0.0);
    Request::Gesture {
        stream: "g".into(),
        t_ms: readings.iter().map(|r| r.0).collect(),
        values: readings.into_iter().map(|r| r.1).collect(),
    }
}

/// Teaches a take of `letter` as a user would: by answering its query, or, where the
/// server was sure, by taking the recognition back with the label.
async fn teach(c: &mut Client, letter: &str, take: u64, new: bool) -> Taught {
    let q: Queued = c.call(gesture(letter, take)).await.unwrap();
    let label = letter.to_string();
    match q.qid {
        Some(qid) if new => c
            .call(Request::New {
                qid,
                label,
                action: None,
            })
            .await
            .unwrap(),
        Some(qid) => c.call(Request::Correct { qid, label }).await.unwrap(),
        None => {
            let undo = Request::Undo {
                stream: Some("g".into()),
                label: Some(label),
                new,
                action: None,
            };
            let undone: Undone = c.call(undo).await.unwrap();
            undone.moved_to.expect("taught where it belongs")
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_reply_decodes_into_its_type() {
    let bank = tempfile::tempdir().unwrap();
    let server = TestServer::start(bank.path()).await;
    let c = Client::connect(server.addr).await.unwrap();
    assert!(
        matches!(c.server(), Message::Hello { channels: 22, .. }),
        "{:?}",
        c.server()
    );
    let mut c = c.with_timeout(Duration::from_secs(10));
    c.hello(Hello::new(Role::Client).name("remote test")).await.unwrap();
    let pong: Pong = c.call(Request::Ping {}).await.unwrap();
    assert!(pong.pong);

    // Teach A, then B, then A again.
    let taught = teach(&mut c, "A", 1, true).await;
    assert_eq!(
        (taught.gesture.as_str(), taught.examples, taught.created),
        ("A", 1, true)
    );
    assert_eq!(taught.stream.as_deref(), Some("g"));
    let first = taught.example.expect("kept");
    match c.next_push().await.unwrap() {
        Some(Message::Classified { decision, qid, .. }) => {
            assert_eq!((decision, qid.is_some()), (Decision::Unknown, true))
        }
        other => panic!("the first push kept is A's classification, not {other:?}"),
    }
    let _ = teach(&mut c, "B", 2, true).await;
    let more = teach(&mut c, "A", 3, false).await;
    assert_eq!((more.examples, more.created), (2, false));

    let listing: Listing = c.call(Request::List { offset: 0, limit: None }).await.unwrap();
    let names: Vec<&str> = listing.gestures.iter().map(|g| g.name.as_str()).collect();
    assert_eq!((names, listing.total, listing.next), (vec!["A", "B"], 2, None));
    let shown: Shown = c
        .call(Request::Show {
            gesture: "A".into(),
            offset: 0,
            limit: None,
        })
        .await
        .unwrap();
    assert_eq!((shown.examples_total, shown.examples[0].id), (2, first));
    assert_eq!(shown.examples[0].origin, Origin::Named);
    assert!(shown.examples[0].readings.is_some());
    let example: ExampleReadings = c
        .call(Request::Example {
            gesture: "A".into(),
            example: first,
            points: Some(10),
        })
        .await
        .unwrap();
    assert_eq!((example.t_ms.len(), example.values[0].len()), (10, 22));

    let bound: Named = c
        .call(Request::Bind {
            gesture: "A".into(),
            action: Action {
                command: "HALT".into(),
                target: None,
            },
        })
        .await
        .unwrap();
    assert_eq!(bound.gesture, "A");
    let _: Named = c.call(Request::Unbind { gesture: "B".into() }).await.unwrap();
    let renamed: Named = c
        .call(Request::Rename {
            from: "B".into(),
            to: "Bee".into(),
        })
        .await
        .unwrap();
    assert_eq!(renamed.gesture, "Bee");
    let retrained: Retrained = c.call(Request::Retrain { gesture: "A".into() }).await.unwrap();
    assert_eq!(retrained.gesture, "A");
    let switch: AutoLearnSet = c
        .call(Request::AutoLearn {
            gesture: Some("A".into()),
            on: false,
        })
        .await
        .unwrap();
    assert!(!switch.on && !switch.effective);
    let seg: Segmentations = c
        .call(Request::Segmentation {
            stream: Some("g".into()),
            mode: Some(SegmentationChoice::Spotting),
        })
        .await
        .unwrap();
    assert_eq!(
        (seg.mode, seg.server),
        (Some(Segmentation::Spotting), Segmentation::Stillness)
    );
    let codebook: CodebookInfo = c.call(Request::Codebook {}).await.unwrap();
    assert_eq!((codebook.channels, codebook.fitted_on), (22, None));
    let stats: Stats = c.call(Request::Stats {}).await.unwrap();
    assert_eq!((stats.gestures_known, stats.counters.learned, stats.clients), (2, 3, 1));

    let removed: Removed = c
        .call(Request::RemoveExample {
            gesture: "A".into(),
            example: first,
        })
        .await
        .unwrap();
    assert_eq!((removed.removed, removed.examples), (first, 1));
    // Undo takes back the newest answer or correction (A's, or Bee's where A's was an undo
    // with a label), whose gesture it leaves with no example: it is gone.
    let undone: Undone = c
        .call(Request::Undo {
            stream: None,
            label: None,
            new: false,
            action: None,
        })
        .await
        .unwrap();
    assert_eq!(undone.restored, Restored::Deleted, "{undone:?}");
    let listing: Listing = c.call(Request::List { offset: 0, limit: None }).await.unwrap();
    assert_eq!(listing.total, 1);
    let left = listing.gestures[0].name.clone();
    assert_ne!(left, undone.gesture);
    let deleted: Named = c.call(Request::Delete { gesture: left.clone() }).await.unwrap();
    assert_eq!(deleted.gesture, left);
    let listing: Listing = c.call(Request::List { offset: 0, limit: None }).await.unwrap();
    assert_eq!(listing.total, 0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn refusals_carry_their_codes_and_pushes_come_in_order() {
    let bank = tempfile::tempdir().unwrap();
    let server = TestServer::start(bank.path()).await;
    let mut c = Client::connect(server.addr)
        .await
        .unwrap()
        .with_timeout(Duration::from_secs(10));
    match c
        .call::<Named>(Request::Delete {
            gesture: "nobody".into(),
        })
        .await
    {
        Err(ClientError::Refused { code, .. }) => assert_eq!(code, ErrorCode::NotFound),
        other => panic!("{other:?}"),
    }
    // A reply of another shape than asked is a decode error, not a wrong value.
    match c.call::<Listing>(Request::Ping {}).await {
        Err(ClientError::Decode { what, .. }) => assert!(what.contains("ping"), "{what}"),
        other => panic!("{other:?}"),
    }
    let subscribed: Subscribed = c
        .call(Request::Subscribe {
            topics: vec![Topic::Classified],
        })
        .await
        .unwrap();
    assert_eq!(subscribed.topics, [Topic::Classified]);

    // Two gestures streamed as readings between start and end: two classified pushes, in order.
    let mut seq = 0;
    for (letter, t0) in [("A", 0.0), ("L", 5000.0)] {
        let started: Started = c
            .call(Request::Start {
                stream: "s".into(),
                seq: None,
            })
            .await
            .unwrap();
        assert!(started.started);
        let items = letter_stream(letter, 1, 7, t0)
            .into_iter()
            .map(|(t_ms, values)| {
                seq += 1;
                ReadingItem { seq, t_ms, values }
            })
            .collect();
        c.send(&Request::Readings {
            stream: "s".into(),
            items,
        })
        .await
        .unwrap();
        let ended: Ended = c
            .call(Request::End {
                stream: "s".into(),
                seq: None,
            })
            .await
            .unwrap();
        assert!(ended.ended);
    }
    let mut spans = Vec::new();
    for _ in 0..2 {
        match c.next_push().await.unwrap() {
            Some(Message::Classified { stream, span, .. }) => {
                assert_eq!(stream, "s");
                spans.push(span.expect("a streamed gesture has a span").start_ms);
            }
            other => panic!("{other:?}"),
        }
    }
    assert!(spans[0] < 5000.0 && spans[1] >= 5000.0, "{spans:?}");
    // A reading of the wrong width, sent with no id: its refusal comes as a push-like error.
    let bad = Request::Reading {
        stream: "s".into(),
        seq: seq + 1,
        t_ms: 9000.0,
        values: vec![0.0; 3],
    };
    c.send(&bad).await.unwrap();
    match c.next_push().await.unwrap() {
        Some(Message::Error { code, re: None, .. }) => assert_eq!(code, ErrorCode::WrongChannels),
        other => panic!("{other:?}"),
    }
}
