//! Fuzzes the NMEA link: arbitrary bytes, in arbitrary chunking, through the push parser and
//! the epoch aggregator; whatever parses must re-encode to something that parses the same.
#![no_main]

use libfuzzer_sys::fuzz_target;
use links::nmea::{GpsAggregator, NmeaParser, encode, parse_sentence};

fuzz_target!(|data: &[u8]| {
    // First byte: chunk size for the push parser, so chunk boundaries are fuzzed too.
    let Some((&chunk, bytes)) = data.split_first() else {
        return;
    };
    let chunk = usize::from(chunk).max(1);

    let mut parser = NmeaParser::new();
    let mut aggregator = GpsAggregator::new();
    let mut results = 0u64;
    for part in bytes.chunks(chunk) {
        for result in parser.feed(part) {
            results += 1;
            let Ok(sentence) = result else { continue };
            let _ = aggregator.push(&sentence);
            if let Ok(encoded) = encode(&sentence) {
                let again = parse_sentence(encoded.as_bytes())
                    .unwrap_or_else(|e| panic!("{encoded:?} from {sentence:?} fails: {e}"));
                assert_eq!(again.kind(), sentence.kind());
                assert_eq!(again.talker(), sentence.talker());
            }
        }
    }
    let _ = aggregator.flush();
    let _ = aggregator.sample_for_cycle();
    let stats = parser.stats();
    assert_eq!(results, stats.sentences_ok + stats.bad_sentences());

    // The whole input as one line must not panic either.
    let _ = parse_sentence(bytes);
});
