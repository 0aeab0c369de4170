//! Bytes from a serial line: the CyberGlove record parser must resynchronise and count,
//! never panic, and account for every byte it was given.
#![no_main]

use gestured::glove::protocol::{Frame, RecordParser};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((&mode, bytes)) = data.split_first() else { return };
    let sensors = if mode & 1 == 0 { 18 } else { 22 };
    let mut p = RecordParser::new(sensors, mode & 2 != 0, mode & 4 != 0);
    let mut records = 0u64;
    for chunk in bytes.chunks(((mode >> 3) as usize).max(1)) {
        p.push(chunk, |f| {
            if let Frame::Record(r) = f {
                assert_eq!(r.values.len(), sensors, "a record has one value per sensor");
                records += 1;
            }
        });
    }
    assert_eq!(p.stats().records, records);
});
