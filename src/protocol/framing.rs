//! Splitting a byte stream into lines with a length limit, without ever buffering more than
//! the limit: an over-long line is reported once and its remaining bytes are skipped up to
//! the next newline. Pure: bytes in, frames out.

/// One frame cut from the stream.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Frame {
    /// A complete line, without its `\n` (and without a trailing `\r`).
    Line(Vec<u8>),
    /// A line longer than the limit; its bytes were discarded.
    TooLong,
}

/// Incremental line splitter.
#[derive(Debug)]
pub struct LineFramer {
    max_line: usize,
    buf: Vec<u8>,
    /// Bytes before `scanned` hold no newline.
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
            scanned: 0,
            discarding: false,
        }
    }

    /// Bytes held, waiting for a newline. Never more than `max_line` + 1 (room for a
    /// trailing `\r`) plus one read.
    pub fn buffered(&self) -> usize {
        self.buf.len()
    }

    /// Appends bytes read from the peer. Call [`Self::next_frame`] until it returns `None`
    /// before pushing more, to keep the buffer bounded.
    pub fn push(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    /// The next complete frame, if the buffer holds one.
    pub fn next_frame(&mut self) -> Option<Frame> {
        loop {
            match self.buf[self.scanned..].iter().position(|&b| b == b'\n') {
                Some(i) => {
                    let end = self.scanned + i;
                    let mut line: Vec<u8> = self.buf.drain(..=end).collect();
                    line.pop();
                    self.scanned = 0;
                    if std::mem::take(&mut self.discarding) {
                        // The tail of a line already reported as too long.
                        continue;
                    }
                    if line.last() == Some(&b'\r') {
                        line.pop();
                    }
                    if line.len() > self.max_line {
                        return Some(Frame::TooLong);
                    }
                    return Some(Frame::Line(line));
                }
                None => {
                    if self.discarding {
                        self.buf.clear();
                        self.scanned = 0;
                        return None;
                    }
                    if self.buf.len() > self.max_line + 1 {
                        // No newline within the limit (+1 for a trailing '\r'): report it
                        // now and drop what is buffered rather than wait for the end.
                        self.buf.clear();
                        self.scanned = 0;
                        self.discarding = true;
                        return Some(Frame::TooLong);
                    }
                    self.scanned = self.buf.len();
                    return None;
                }
            }
        }
    }

    /// What is left when the peer closes: a final line without a newline.
    pub fn finish(&mut self) -> Option<Frame> {
        if self.discarding || self.buf.is_empty() {
            self.buf.clear();
            return None;
        }
        let mut line = std::mem::take(&mut self.buf);
        if line.last() == Some(&b'\r') {
            line.pop();
        }
        Some(if line.len() > self.max_line {
            Frame::TooLong
        } else {
            Frame::Line(line)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frames(max: usize, chunks: &[&[u8]]) -> Vec<Frame> {
        let mut f = LineFramer::new(max);
        let mut out = Vec::new();
        for c in chunks {
            f.push(c);
            while let Some(x) = f.next_frame() {
                out.push(x);
            }
            assert!(f.buffered() <= max + 1 + c.len());
        }
        out.extend(f.finish());
        out
    }

    #[test]
    fn splits_lines_across_chunks() {
        let got = frames(10, &[b"ab", b"c\nde\r\n", b"f"]);
        assert_eq!(
            got,
            vec![
                Frame::Line(b"abc".to_vec()),
                Frame::Line(b"de".to_vec()),
                Frame::Line(b"f".to_vec())
            ]
        );
    }

    #[test]
    fn long_lines_are_reported_once_and_skipped() {
        let long = vec![b'x'; 50];
        let got = frames(10, &[b"ok\n", &long, &long, b"\nnext\n"]);
        assert_eq!(
            got,
            vec![
                Frame::Line(b"ok".to_vec()),
                Frame::TooLong,
                Frame::Line(b"next".to_vec())
            ]
        );
        // A long line that arrives whole is caught too.
        let got = frames(3, &[b"abcdef\nab\n"]);
        assert_eq!(got, vec![Frame::TooLong, Frame::Line(b"ab".to_vec())]);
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
