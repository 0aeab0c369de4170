//! Lines to requests, with a stable error code for every way a line can be wrong; and the
//! one request encoded on the hot path, a collector's `reading`.

use serde::{Deserialize, Serialize};
use serde_json::Value;

use super::{Envelope, ErrorCode, ProtoError, Request, MAX_CHANNELS, MAX_ID_LEN, REQUEST_TYPES};

/// A `reading` line as a collector sends it (no newline), encoded from borrowed fields
/// rather than through a [`Request`]: it is made for every sample a glove takes.
pub fn reading_line(stream: &str, seq: u64, t_ms: f64, values: &[f64]) -> String {
    #[derive(Serialize)]
    #[serde(tag = "type", rename = "reading")]
    struct Line<'a> {
        stream: &'a str,
        seq: u64,
        t_ms: f64,
        values: &'a [f64],
    }
    serde_json::to_string(&Line {
        stream,
        seq,
        t_ms,
        values,
    })
    .expect("readings serialise")
}

/// Decodes one line. On error, also returns the id if the line was JSON with one, so that
/// the error can be matched to its request.
pub fn decode(line: &[u8]) -> Result<Envelope, (Option<Value>, ProtoError)> {
    decode_fast(line).map_or_else(|| decode_carefully(line), Ok)
}

/// The fast path for well-formed lines (readings above all): straight into the request
/// type, without building a JSON tree first. `None` for anything it is not sure of; the
/// careful path then finds the right error code.
fn decode_fast(line: &[u8]) -> Option<Envelope> {
    if let Some(reading) = decode_reading(line) {
        return Some(reading);
    }
    #[derive(Deserialize)]
    struct WithId {
        #[serde(default)]
        id: Option<Value>,
        #[serde(flatten)]
        request: Request,
    }
    let WithId { id, request } = serde_json::from_slice::<WithId>(line).ok()?;
    (id.as_ref().is_none_or(|v| v.is_string() || v.is_number()) && validate(&request).is_ok())
        .then_some(Envelope { id, request })
}

/// The fast path's fast path, for the line a collector sends 100 times a second per glove:
/// a plain struct, which serde decodes as the fields arrive, where the tagged enum behind
/// `flatten` buffers every value of the line first.
fn decode_reading(line: &[u8]) -> Option<Envelope> {
    #[derive(Deserialize)]
    #[serde(deny_unknown_fields)]
    struct ReadingLine<'a> {
        #[serde(rename = "type", borrow)]
        kind: &'a str,
        #[serde(default)]
        id: Option<Value>,
        stream: String,
        seq: u64,
        t_ms: f64,
        #[serde(deserialize_with = "reading_values")]
        values: Vec<f64>,
    }
    let r: ReadingLine = serde_json::from_slice(line).ok()?;
    let request = Request::Reading {
        stream: r.stream,
        seq: r.seq,
        t_ms: r.t_ms,
        values: r.values,
    };
    (r.kind == "reading" && r.id.as_ref().is_none_or(|v| v.is_string() || v.is_number()) && validate(&request).is_ok())
        .then_some(Envelope { id: r.id, request })
}

/// Room made at once for a reading's values: a CyberGlove sends 18 or 22.
const VALUES_CAPACITY: usize = 32;

/// A reading's values, into a vector made once with room for a glove's: serde's own
/// vector starts empty (JSON gives no length) and grows four times for 22 values.
fn reading_values<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
    struct Values;
    impl<'de> serde::de::Visitor<'de> for Values {
        type Value = Vec<f64>;
        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str("an array of numbers")
        }
        fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut seq: A) -> Result<Vec<f64>, A::Error> {
            let mut values = Vec::with_capacity(seq.size_hint().unwrap_or(VALUES_CAPACITY).min(MAX_CHANNELS));
            while let Some(x) = seq.next_element()? {
                values.push(x);
            }
            Ok(values)
        }
    }
    d.deserialize_seq(Values)
}

/// Decodes a line step by step, so that whatever is wrong gets its own error code.
fn decode_carefully(line: &[u8]) -> Result<Envelope, (Option<Value>, ProtoError)> {
    let text = std::str::from_utf8(line).map_err(|e| (None, ProtoError::new(ErrorCode::BadUtf8, e.to_string())))?;
    let mut value: Value =
        serde_json::from_str(text).map_err(|e| (None, ProtoError::new(ErrorCode::BadJson, e.to_string())))?;
    let Some(object) = value.as_object_mut() else {
        return Err((
            None,
            ProtoError::new(ErrorCode::BadJson, "a message must be a JSON object"),
        ));
    };
    let id = object.remove("id");
    if let Some(bad) = id.as_ref().filter(|v| !(v.is_string() || v.is_number())) {
        return Err((
            None,
            ProtoError::new(
                ErrorCode::BadField,
                format!("id must be a string or a number, not {bad}"),
            ),
        ));
    }
    let fail = |code, message: String| Err((id.clone(), ProtoError::new(code, message)));
    match object.get("type") {
        None => return fail(ErrorCode::UnknownType, "missing \"type\"".into()),
        Some(Value::String(t)) if !REQUEST_TYPES.contains(&t.as_str()) => {
            return fail(
                ErrorCode::UnknownType,
                format!("unknown type {t:?}; known: {}", REQUEST_TYPES.join(", ")),
            )
        }
        Some(Value::String(_)) => {}
        Some(other) => {
            return fail(
                ErrorCode::UnknownType,
                format!("\"type\" must be a string, not {other}"),
            )
        }
    }
    let request: Request = match serde_json::from_value(value) {
        Ok(r) => r,
        Err(e) => return fail(ErrorCode::BadField, e.to_string()),
    };
    if let Err(e) = validate(&request) {
        return Err((id, e));
    }
    Ok(Envelope { id, request })
}

/// Range checks serde cannot express.
fn validate(r: &Request) -> Result<(), ProtoError> {
    let bad = |m: String| Err(ProtoError::new(ErrorCode::BadValue, m));
    let check_id = |what: &str, s: &str| {
        if s.is_empty() || s.len() > MAX_ID_LEN {
            return bad(format!("{what} must be 1-{MAX_ID_LEN} bytes"));
        }
        Ok(())
    };
    let check_values = |v: &[f64]| {
        if v.is_empty() || v.len() > MAX_CHANNELS {
            return bad(format!("a reading has 1-{MAX_CHANNELS} values, not {}", v.len()));
        }
        if v.iter().any(|x| !x.is_finite()) {
            return bad("values must be finite numbers".into());
        }
        Ok(())
    };
    let check_time = |t: f64| {
        if !t.is_finite() || !(0.0..=1e15).contains(&t) {
            return bad(format!("t_ms must be a finite time in [0, 1e15], not {t}"));
        }
        Ok(())
    };
    let check_action = |a: Option<&crate::core::bank::Action>| match a.map(|a| a.check()) {
        Some(Err(e)) => bad(e.to_string()),
        _ => Ok(()),
    };
    match r {
        Request::Reading {
            stream, t_ms, values, ..
        } => {
            check_id("stream", stream)?;
            check_time(*t_ms)?;
            check_values(values)
        }
        Request::Readings { stream, items } => {
            check_id("stream", stream)?;
            if items.is_empty() || items.len() > 1000 {
                return bad("a batch has 1-1000 readings".into());
            }
            items.iter().try_for_each(|i| {
                check_time(i.t_ms)?;
                check_values(&i.values)
            })
        }
        Request::Start { stream, .. } | Request::End { stream, .. } => check_id("stream", stream),
        Request::Segmentation { stream, .. } => stream.iter().try_for_each(|s| check_id("stream", s)),
        Request::Gesture { stream, t_ms, values } => {
            check_id("stream", stream)?;
            if t_ms.is_empty() || t_ms.len() != values.len() {
                return bad("a gesture needs as many t_ms as value lists, at least one".into());
            }
            t_ms.iter().try_for_each(|&t| check_time(t))?;
            values.iter().try_for_each(|v| check_values(v))
        }
        Request::New { qid, action, .. } => {
            check_id("qid", qid)?;
            check_action(action.as_ref())
        }
        Request::Bind { action, .. } => check_action(Some(action)),
        Request::Undo { action, .. } => check_action(action.as_ref()),
        Request::Confirm { qid } | Request::Correct { qid, .. } => check_id("qid", qid),
        Request::Example { points: Some(p), .. } if !(2..=super::MAX_EXAMPLE_POINTS).contains(p) => {
            bad(format!("points must be 2 to {}, not {p}", super::MAX_EXAMPLE_POINTS))
        }
        Request::Hello { proto, .. } if *proto == 0 => bad("proto must be at least 1".into()),
        // The name goes into every log line about the connection.
        Request::Hello {
            name, session, device, ..
        } => {
            name.iter().try_for_each(|n| check_id("name", n))?;
            session.iter().try_for_each(|s| check_id("session", s))?;
            device
                .iter()
                .try_for_each(|d| d.check().or_else(|e| bad(e.to_string())))
        }
        _ => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::Role;

    #[test]
    fn a_reading_line_decodes_to_its_request() {
        let line = reading_line("glove-1", 17, 1234.5, &[1.0, -2.25]);
        assert_eq!(
            line,
            r#"{"type":"reading","stream":"glove-1","seq":17,"t_ms":1234.5,"values":[1.0,-2.25]}"#
        );
        let e = decode(line.as_bytes()).unwrap();
        assert_eq!(
            e.request,
            Request::Reading {
                stream: "glove-1".into(),
                seq: 17,
                t_ms: 1234.5,
                values: vec![1.0, -2.25],
            }
        );
    }

    fn code(line: &str) -> ErrorCode {
        decode(line.as_bytes()).unwrap_err().1.code
    }

    #[test]
    fn decodes_the_documented_shapes() {
        let e = decode(br#"{"type":"reading","stream":"glove-1","seq":17,"t_ms":1234.5,"values":[1,2]}"#).unwrap();
        assert!(matches!(e.request, Request::Reading { seq: 17, .. }));
        let e = decode(br#"{"type":"correct","qid":"q7","label":"B","id":"a2"}"#).unwrap();
        assert_eq!(e.id, Some(Value::from("a2")));
        let e = decode(br#"{"type":"new","qid":"q7","label":"halt","action":{"command":"stop"}}"#).unwrap();
        assert!(matches!(e.request, Request::New { action: Some(_), .. }));
        let e = decode(br#"{"type":"hello","proto":1,"role":"collector","name":"x","token":"t"}"#).unwrap();
        assert!(matches!(
            e.request,
            Request::Hello {
                role: Role::Collector,
                ..
            }
        ));
        decode(br#"{"type":"list"}"#).unwrap();
    }

    #[test]
    fn well_formed_lines_take_the_fast_path() {
        let reading = br#"{"type":"reading","stream":"g","seq":1,"t_ms":0,"values":[1,2],"id":"r"}"#;
        assert!(decode_fast(reading).is_some());
        assert!(decode_fast(br#"{"type":"ping","extra":1}"#).is_none());
        assert!(decode_fast(br#"{"type":"ping","id":[1]}"#).is_none());
        assert_eq!(decode_fast(reading), decode_carefully(reading).ok());
    }

    #[test]
    fn the_fast_path_reads_any_number_of_values() {
        // Below, at and past the room made at once, and the protocol's limit.
        for n in [1, 22, VALUES_CAPACITY, VALUES_CAPACITY + 1, 100, MAX_CHANNELS] {
            let values: Vec<f64> = (0..n).map(|i| i as f64 * 0.5 - 3.25).collect();
            let line = reading_line("g", 3, 1.5, &values);
            let fast = decode_reading(line.as_bytes()).expect("a well-formed reading");
            assert_eq!(Some(&fast), decode_carefully(line.as_bytes()).ok().as_ref());
            assert!(matches!(fast.request, Request::Reading { values: v, .. } if v == values));
        }
        let too_many = reading_line("g", 3, 1.5, &vec![1.0; MAX_CHANNELS + 1]);
        assert!(decode_reading(too_many.as_bytes()).is_none());
        assert!(decode_reading(br#"{"type":"reading","stream":"g","seq":1,"t_ms":0,"values":[1,"x"]}"#).is_none());
    }

    #[test]
    fn readings_decode_as_the_careful_path_decodes_them() {
        let same = [
            &br#"{"type":"reading","stream":"g","seq":1,"t_ms":0,"values":[1,2],"id":"r"}"#[..],
            br#"{"values":[1.5e2,-2],"t_ms":12.25,"seq":9,"stream":"glove-1","type":"reading"}"#,
            br#"{"type":"reading","stream":"g\u0031","seq":1,"t_ms":0,"values":[1],"id":7}"#,
        ];
        for line in same {
            assert_eq!(
                decode_fast(line),
                decode_carefully(line).ok(),
                "{}",
                String::from_utf8_lossy(line)
            );
        }
        // Escaped in its type, another message, an extra field, a duplicate, a bad id or
        // a bad value: not for this path.
        for line in [
            &br#"{"type":"readin\u0067","stream":"g","seq":1,"t_ms":0,"values":[1]}"#[..],
            br#"{"type":"end","stream":"g"}"#,
            br#"{"type":"reading","stream":"g","seq":1,"t_ms":0,"values":[1],"x":1}"#,
            br#"{"type":"reading","stream":"g","seq":1,"seq":2,"t_ms":0,"values":[1]}"#,
            br#"{"type":"reading","stream":"g","seq":1,"t_ms":0,"values":[1],"id":[1]}"#,
            br#"{"type":"reading","stream":"g","seq":1,"t_ms":-1,"values":[1]}"#,
        ] {
            assert_eq!(decode_reading(line), None, "{}", String::from_utf8_lossy(line));
        }
    }

    #[test]
    fn every_bad_line_has_its_code() {
        assert_eq!(decode(b"\xff\xfe").unwrap_err().1.code, ErrorCode::BadUtf8);
        assert_eq!(code("not json"), ErrorCode::BadJson);
        assert_eq!(code("[1,2]"), ErrorCode::BadJson);
        assert_eq!(code(r#"{"id":1}"#), ErrorCode::UnknownType);
        assert_eq!(code(r#"{"type":"fly"}"#), ErrorCode::UnknownType);
        assert_eq!(code(r#"{"type":7}"#), ErrorCode::UnknownType);
        assert_eq!(code(r#"{"type":"confirm"}"#), ErrorCode::BadField);
        assert_eq!(code(r#"{"type":"confirm","qid":5}"#), ErrorCode::BadField);
        assert_eq!(code(r#"{"type":"ping","extra":1}"#), ErrorCode::BadField);
        assert_eq!(
            code(r#"{"type":"reading","stream":"s","seq":-1,"t_ms":0,"values":[1]}"#),
            ErrorCode::BadField
        );
        assert_eq!(
            code(r#"{"type":"reading","stream":"s","seq":1,"t_ms":-5,"values":[1]}"#),
            ErrorCode::BadValue
        );
        assert_eq!(
            code(r#"{"type":"reading","stream":"s","seq":1,"t_ms":0,"values":[]}"#),
            ErrorCode::BadValue
        );
        assert_eq!(
            code(r#"{"type":"reading","stream":"","seq":1,"t_ms":0,"values":[1]}"#),
            ErrorCode::BadValue
        );
        assert_eq!(
            code(r#"{"type":"reading","stream":"s","seq":1,"t_ms":1e400,"values":[1]}"#),
            ErrorCode::BadJson
        );
        assert_eq!(
            code(r#"{"type":"gesture","t_ms":[0,1],"values":[[1]]}"#),
            ErrorCode::BadValue
        );
        // The id comes back with the error when it can be read.
        let (id, _) = decode(br#"{"type":"confirm","id":"x9"}"#).unwrap_err();
        assert_eq!(id, Some(Value::from("x9")));
    }
}
