//! Splitting a byte stream into lines with a length limit, without ever buffering more than
//! the limit: an over-long line is reported once and its remaining bytes are skipped up to
//! the next newline. Pure: bytes in, frames out.

/// One frame cut from the stream.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Frame<'a> {
    /// A complete line, without its `\n` (and without a trailing `\r`), borrowed from the
    /// framer until the next call.
    Line(&'a [u8]),
    /// A line longer than the limit; its bytes were discarded.
    TooLong,
}

/// Incremental line splitter. Lines are handed out in place; consumed bytes are dropped at
/// the next [`LineFramer::push`], so a reading costs one copy in and no allocation.
#[derive(Debug)]
pub struct LineFramer {
    max_line: usize,
    buf: Vec<u8>,
    /// Bytes before `start` were handed out already.
    start: usize,
    /// Bytes from `start` to `scanned` hold no newline.
    scanned: usize,
    /// Skipping the rest of an over-long line.
    discarding: bool,
}

impl LineFramer {
    /// A framer for lines of at most `max_line` bytes (excluding the newline).
    pub fn new(max_line: usize) -> Self {
        Self {
            max_line,
            buf: Vec::new(),
            start: 0,
            scanned: 0,
            discarding: false,
        }
    }

    /// Bytes held, waiting for a newline. Never more than `max_line` + 1 (room for a
    /// trailing `\r`) plus one read.
    pub fn buffered(&self) -> usize {
        self.buf.len() - self.start
    }

    /// Appends bytes read from the stream.
    pub fn push(&mut self, bytes: &[u8]) {
        if self.start > 0 {
            // Usually everything was consumed and this is a truncation; otherwise the
            // unfinished line (at most the limit) moves to the front.
            self.buf.drain(..self.start);
            self.scanned -= self.start;
            self.start = 0;
        }
        self.buf.extend_from_slice(bytes);
    }

    /// The next complete line, or an over-long one's report, if the bytes pushed so far
    /// hold one.
    pub fn next_frame(&mut self) -> Option<Frame<'_>> {
        loop {
            match memchr::memchr(b'\n', &self.buf[self.scanned..]) {
                Some(i) => {
                    let (from, end) = (self.start, self.scanned + i);
                    self.start = end + 1;
                    self.scanned = self.start;
                    if std::mem::take(&mut self.discarding) {
                        // The tail of a line already reported as too long.
                        continue;
                    }
                    return Some(self.line(from, end));
                }
                None => {
                    if self.discarding {
                        self.clear();
                        return None;
                    }
                    if self.buffered() > self.max_line + 1 {
                        // No newline within the limit (+1 for a trailing '\r'): report it
                        // now and drop what is buffered rather than wait for the end.
                        self.clear();
                        self.discarding = true;
                        return Some(Frame::TooLong);
                    }
                    self.scanned = self.buf.len();
                    return None;
                }
            }
        }
    }

    /// The stream ended: what is left, as a last line without its newline.
    pub fn finish(&mut self) -> Option<Frame<'_>> {
        let (from, end) = (self.start, self.buf.len());
        self.start = end;
        self.scanned = end;
        if std::mem::take(&mut self.discarding) || from == end {
            return None;
        }
        Some(self.line(from, end))
    }

    /// The line in `buf[from..end]`, a trailing `\r` removed, checked against the limit.
    fn line(&self, from: usize, end: usize) -> Frame<'_> {
        let mut line = &self.buf[from..end];
        if let [rest @ .., b'\r'] = line {
            line = rest;
        }
        if line.len() > self.max_line {
            Frame::TooLong
        } else {
            Frame::Line(line)
        }
    }

    fn clear(&mut self) {
        self.buf.clear();
        self.start = 0;
        self.scanned = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Frames of `chunks` pushed one by one: `Some(line)`, or `None` for a too-long line.
    fn frames(max: usize, chunks: &[&[u8]]) -> Vec<Option<Vec<u8>>> {
        let owned = |f: Frame| match f {
            Frame::Line(l) => Some(l.to_vec()),
            Frame::TooLong => None,
        };
        let mut f = LineFramer::new(max);
        let mut out = Vec::new();
        for c in chunks {
            f.push(c);
            assert!(f.buffered() <= max + 1 + c.len());
            while let Some(x) = f.next_frame() {
                out.push(owned(x));
            }
        }
        out.extend(f.finish().map(owned));
        assert_eq!(f.finish(), None, "finish hands out the rest once");
        out
    }

    fn line(s: &[u8]) -> Option<Vec<u8>> {
        Some(s.to_vec())
    }

    #[test]
    fn splits_lines_across_chunks() {
        let got = frames(10, &[b"ab", b"c\nde\r\n", b"f"]);
        assert_eq!(got, vec![line(b"abc"), line(b"de"), line(b"f")]);
    }

    #[test]
    fn long_lines_are_reported_once_and_skipped() {
        let long = vec![b'x'; 50];
        let got = frames(10, &[b"ok\n", &long, &long, b"\nnext\n"]);
        assert_eq!(got, vec![line(b"ok"), None, line(b"next")]);
        // A long line that arrives whole is caught too.
        let got = frames(3, &[b"abcdef\nab\n"]);
        assert_eq!(got, vec![None, line(b"ab")]);
    }

    #[test]
    fn framing_does_not_depend_on_chunking() {
        let text: &[u8] = b"one\ntwo two\n\nthree\r\nxxxxxxxxxxxxxxxxxxxxxxxx\nfour";
        let whole = frames(8, &[text]);
        for size in 1..text.len() {
            let chunks: Vec<&[u8]> = text.chunks(size).collect();
            assert_eq!(frames(8, &chunks), whole, "chunk size {size}");
        }
    }
}
