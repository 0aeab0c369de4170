//! The latency of a dependent load on this machine by working-set size: a pointer chase
//! over a random cycle with one pointer per 64-byte line, so that every load waits for
//! the one before and no prefetcher can guess the next. It gives the cost of a cache miss
//! at each level, against which a step whose state is out of cache is bounded
//! (docs/BENCHMARKS.md, the recognition core's segmenting rows).
//!
//!     cargo bench --bench memory

use rand::seq::SliceRandom;
use rand::SeedableRng;

const LINE_WORDS: usize = 64 / std::mem::size_of::<usize>();

fn main() {
    for kb in [16, 256, 4 << 10, 16 << 10, 64 << 10, 256 << 10] {
        let lines = kb * 1024 / 64;
        let mut order: Vec<usize> = (0..lines).collect();
        order.shuffle(&mut rand_chacha::ChaCha8Rng::seed_from_u64(1));
        let mut next = vec![0usize; lines * LINE_WORDS];
        for (i, &line) in order.iter().enumerate() {
            next[line * LINE_WORDS] = order[(i + 1) % lines] * LINE_WORDS;
        }
        // Once round to fault the pages in and warm what fits, then timed.
        let mut p = 0;
        for _ in 0..lines {
            p = next[p];
        }
        let steps = (lines * 20).clamp(2_000_000, 20_000_000);
        let start = std::time::Instant::now();
        for _ in 0..steps {
            p = next[p];
        }
        let ns = start.elapsed().as_secs_f64() / steps as f64 * 1e9;
        println!("{:>9} KB: {ns:6.1} ns per dependent load", kb);
        std::hint::black_box(p);
    }
}
