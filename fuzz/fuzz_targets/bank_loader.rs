//! A bank directory's files as found after a crash or by a careless hand: a snapshot that
//! does not parse or validate is an error, a journal with damage is cut (torn tail) or
//! refused (damage in the middle), never a panic; whatever loads is a valid bank.
#![no_main]

use gestured::core::bank::Bank;
use gestured::core::bank::Op;
use gestured::server::store::{decode_journal, encode_record, Change};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(bank) = serde_json::from_slice::<Bank>(data) {
        // What loads round-trips.
        let again: Bank = serde_json::from_str(&serde_json::to_string(&bank).unwrap()).unwrap();
        assert_eq!(again.gestures(), bank.gestures());
    }
    match decode_journal(data) {
        Ok((ops, good)) => {
            assert!(good <= data.len());
            let encoded: Vec<u8> = ops
                .iter()
                .flat_map(|e| encode_record(e.n, &Change::new(&e.op)))
                .collect();
            assert_eq!(encoded.len(), good, "the good prefix is exactly the records read");
        }
        Err(at) => assert!((at as usize) < data.len()),
    }
    let _ = serde_json::from_slice::<Op>(data);
});
