//! OSC packets to and from the protocol's terms: the addresses and argument layouts of
//! proto/PROTOCOL.md ("OSC"). No sockets here.

use rosc::{OscMessage, OscPacket, OscType};
use serde_json::Value;

use crate::protocol::{MAX_CHANNELS, MAX_ID_LEN};

/// Most messages taken from one packet (bundles nest; a packet is at most a datagram).
const MAX_MESSAGES: usize = 1000;

/// What an incoming OSC message asks.
#[derive(Clone, Debug, PartialEq)]
pub enum Input {
    /// A reading of a stream.
    Reading {
        /// The stream.
        stream: String,
        /// Its values.
        values: Vec<f64>,
    },
    /// Begin a gesture on a stream (`start`).
    Start(String),
    /// End the gesture under way on a stream (`end`).
    End(String),
}

/// The inputs of `packet`, messages of bundles in order; `wek_stream` names the stream of
/// Wekinator's `/wek/inputs`. A message that is not one of ours is an error, and so is the
/// rest of its packet.
pub fn inputs(packet: &OscPacket, wek_stream: &str) -> Result<Vec<Input>, String> {
    let mut out = Vec::new();
    collect(packet, wek_stream, &mut out)?;
    Ok(out)
}

fn collect(packet: &OscPacket, wek_stream: &str, out: &mut Vec<Input>) -> Result<(), String> {
    match packet {
        OscPacket::Bundle(b) => b.content.iter().try_for_each(|p| collect(p, wek_stream, out)),
        OscPacket::Message(m) => {
            if out.len() >= MAX_MESSAGES {
                return Err(format!("more than {MAX_MESSAGES} messages in one packet"));
            }
            out.push(input(m, wek_stream)?);
            Ok(())
        }
    }
}

fn input(m: &OscMessage, wek_stream: &str) -> Result<Input, String> {
    let stream = |args: &[OscType]| match args.first() {
        Some(OscType::String(s)) if !s.is_empty() && s.len() <= MAX_ID_LEN => Ok(s.clone()),
        _ => Err(format!(
            "{} needs the stream's name (1-{MAX_ID_LEN} bytes) as its first argument",
            m.addr
        )),
    };
    match m.addr.as_str() {
        "/gestured/reading" => Ok(Input::Reading {
            stream: stream(&m.args)?,
            values: numbers(&m.addr, &m.args[1..])?,
        }),
        "/gestured/start" => Ok(Input::Start(stream(&m.args)?)),
        "/gestured/end" => Ok(Input::End(stream(&m.args)?)),
        "/wek/inputs" => Ok(Input::Reading {
            stream: wek_stream.to_string(),
            values: numbers(&m.addr, &m.args)?,
        }),
        other => Err(format!(
            "address {other:?} is not /gestured/reading, /gestured/start, /gestured/end or /wek/inputs"
        )),
    }
}

/// Arguments as values: floats, doubles and integers, 1 to 256 of them, finite.
fn numbers(addr: &str, args: &[OscType]) -> Result<Vec<f64>, String> {
    if args.is_empty() || args.len() > MAX_CHANNELS {
        return Err(format!("{addr} carries 1-{MAX_CHANNELS} values, not {}", args.len()));
    }
    args.iter()
        .map(|a| {
            let x = match a {
                OscType::Float(x) => f64::from(*x),
                OscType::Double(x) => *x,
                OscType::Int(x) => f64::from(*x),
                OscType::Long(x) => *x as f64,
                other => return Err(format!("{addr}: values are numbers, not {other:?}")),
            };
            match x.is_finite() {
                true => Ok(x),
                false => Err(format!("{addr}: values must be finite")),
            }
        })
        .collect()
}

/// The OSC message for a push, if it is one that is sent as OSC: `classified`, `query` and
/// `action`.
pub fn message(push: &Value) -> Option<OscMessage> {
    let text = |key: &str| OscType::String(push[key].as_str().unwrap_or("").to_string());
    let (addr, mut args) = match push["type"].as_str()? {
        "classified" => (
            "/gestured/classified",
            vec![text("stream"), text("gesture"), text("decision")],
        ),
        "query" => (
            "/gestured/query",
            vec![text("qid"), text("stream"), text("reason"), text("best")],
        ),
        "action" => (
            "/gestured/action",
            vec![
                text("gesture"),
                OscType::String(push["action"]["command"].as_str().unwrap_or("").to_string()),
                text("stream"),
            ],
        ),
        _ => return None,
    };
    if push["type"] == "classified" {
        // V is absent with fewer than two gestures: left out then, never sent as a number.
        if let Some(v) = push["v"].as_f64() {
            args.push(OscType::Float(v as f32));
        }
    }
    Some(OscMessage {
        addr: addr.to_string(),
        args,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rosc::OscBundle;
    use serde_json::json;

    fn msg(addr: &str, args: Vec<OscType>) -> OscPacket {
        OscPacket::Message(OscMessage {
            addr: addr.into(),
            args,
        })
    }

    #[test]
    fn readings_ends_and_wekinator_inputs_are_read_in_order_from_nested_bundles() {
        let s = || OscType::String("phone".into());
        let bundle = OscPacket::Bundle(OscBundle {
            timetag: (0, 1).into(),
            content: vec![
                msg("/gestured/start", vec![s()]),
                OscPacket::Bundle(OscBundle {
                    timetag: (0, 1).into(),
                    content: vec![msg(
                        "/gestured/reading",
                        vec![s(), OscType::Float(1.5), OscType::Int(2), OscType::Double(-3.0)],
                    )],
                }),
                msg("/gestured/end", vec![s()]),
                msg("/wek/inputs", vec![OscType::Float(0.25)]),
            ],
        });
        assert_eq!(
            inputs(&bundle, "osc-1").unwrap(),
            vec![
                Input::Start("phone".into()),
                Input::Reading {
                    stream: "phone".into(),
                    values: vec![1.5, 2.0, -3.0]
                },
                Input::End("phone".into()),
                Input::Reading {
                    stream: "osc-1".into(),
                    values: vec![0.25]
                },
            ]
        );
    }

    #[test]
    fn messages_that_are_not_ours_say_why() {
        let bad = [
            (msg("/other", vec![]), "is not /gestured/reading"),
            (msg("/gestured/reading", vec![OscType::Float(1.0)]), "stream's name"),
            (
                msg("/gestured/reading", vec![OscType::String("s".into())]),
                "1-256 values, not 0",
            ),
            (
                msg("/wek/inputs", vec![OscType::String("x".into())]),
                "values are numbers",
            ),
            (msg("/wek/inputs", vec![OscType::Float(f32::NAN)]), "finite"),
            (
                msg("/gestured/end", vec![OscType::String("x".repeat(65))]),
                "1-64 bytes",
            ),
        ];
        for (packet, says) in bad {
            let e = inputs(&packet, "w").unwrap_err();
            assert!(e.contains(says), "{e}");
        }
    }

    #[test]
    fn pushes_become_messages_with_v_only_where_there_is_one() {
        let m =
            message(&json!({"type":"classified","stream":"g","gesture":"wave","decision":"certain","v":-2.5})).unwrap();
        assert_eq!(m.addr, "/gestured/classified");
        assert_eq!(
            m.args,
            vec![
                OscType::String("g".into()),
                OscType::String("wave".into()),
                OscType::String("certain".into()),
                OscType::Float(-2.5)
            ]
        );
        let m =
            message(&json!({"type":"classified","stream":"g","gesture":null,"decision":"unknown","v":null})).unwrap();
        assert_eq!(m.args.len(), 3);
        assert_eq!(m.args[1], OscType::String(String::new()));
        let m = message(&json!({"type":"action","gesture":"halt","action":{"command":"STOP"},"stream":"g"})).unwrap();
        assert_eq!(m.args[1], OscType::String("STOP".into()));
        assert!(message(&json!({"type":"learned"})).is_none());
    }
}
