//! Bounded raw-deflate (RFC 1951) inflation with `flate2`, and the zip CRC-32 with `crc32fast`.
//!
//! The bounds are the caller's: [`inflate`] writes into a buffer the caller sized from what it
//! checked (a member's declared size, or the prefix it wants), reads its input through a reader
//! the caller limited (`Read::take`), and refuses the first byte of output past the buffer's end,
//! so that a stream that inflates to more than declared (a "zip bomb") costs no more than the
//! declared size and is never inflated further.

use flate2::{Decompress, FlushDecompress, Status};
use std::io::Read;

/// Why a stream did not inflate to the buffer the caller sized.
#[derive(Debug, PartialEq)]
pub(super) enum Error {
    /// The stream inflates to more than the buffer.
    TooLong,
    /// The stream ended after this many bytes, short of the buffer.
    TooShort(usize),
    /// The input ended inside the stream.
    Truncated,
    /// The stream is not valid deflate (the decoder's message).
    Corrupt(String),
    /// The input could not be read.
    Read(String),
}

impl Error {
    /// The reason, for a message; `declared` is the member's declared size.
    pub fn describe(&self, declared: Option<u64>) -> String {
        match (self, declared) {
            (Error::TooLong, Some(e)) => format!(
                "inflates to more than the {e} bytes its zip entry and .npy header declare: \
                 refused (a zip bomb?)"
            ),
            (Error::TooLong, None) => "inflates to more than declared (a zip bomb?)".into(),
            (Error::TooShort(n), Some(e)) => {
                format!("inflates to only {n} of the {e} bytes declared (truncated)")
            }
            (Error::TooShort(n), None) => {
                format!("inflates to only {n} bytes (truncated)")
            }
            (Error::Truncated, _) => "the deflate stream ends early (truncated)".into(),
            (Error::Corrupt(m), _) => format!("corrupt deflate stream: {m}"),
            (Error::Read(m), _) => format!("cannot read: {m}"),
        }
    }
}

/// Compressed bytes read from the input at a time.
const CHUNK: usize = 1 << 16;

/// Inflate the raw-deflate stream read from `input` into `out`. With `prefix`, stop once `out`
/// is full and return how much was written (less when the stream ends first); without, the
/// stream must fill `out` exactly ([`Error::TooLong`] at its first byte past the end,
/// [`Error::TooShort`] when it ends before). Bytes after the end of the stream are not read.
pub(super) fn inflate(mut input: impl Read, out: &mut [u8], prefix: bool) -> Result<usize, Error> {
    let mut d = Decompress::new(false);
    let mut buf = vec![0u8; CHUNK];
    let (mut lo, mut hi, mut eof) = (0usize, 0usize, false);
    let mut pos = 0usize;
    // Where a stream that has filled `out` would write its next byte.
    let mut past_end = [0u8; 1];
    loop {
        if lo == hi && !eof {
            hi = loop {
                match input.read(&mut buf) {
                    Ok(n) => break n,
                    Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                    Err(e) => return Err(Error::Read(e.to_string())),
                }
            };
            lo = 0;
            eof = hi == 0;
        }
        let full = pos == out.len();
        if full && prefix {
            return Ok(pos);
        }
        let dst: &mut [u8] = if full { &mut past_end } else { &mut out[pos..] };
        let flush = if eof {
            FlushDecompress::Finish
        } else {
            FlushDecompress::None
        };
        let (in0, out0) = (d.total_in(), d.total_out());
        let status = d
            .decompress(&buf[lo..hi], dst, flush)
            .map_err(|e| Error::Corrupt(e.to_string()))?;
        let used = (d.total_in() - in0) as usize;
        let made = (d.total_out() - out0) as usize;
        if full && made > 0 {
            return Err(Error::TooLong);
        }
        lo += used;
        pos += made;
        if status == Status::StreamEnd {
            if !prefix && pos < out.len() {
                return Err(Error::TooShort(pos));
            }
            return Ok(pos);
        }
        if used == 0 && made == 0 {
            if eof {
                return Err(Error::Truncated);
            }
            if lo < hi {
                // Input and room, but no progress: the decoder is stuck on this stream.
                return Err(Error::Corrupt("the decoder makes no progress".into()));
            }
        }
    }
}

/// The zip CRC-32 of `data`.
pub(super) fn crc32(data: &[u8]) -> u32 {
    crc32fast::hash(data)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A bit writer for hand-made deflate streams.
    #[derive(Default)]
    struct BitW {
        out: Vec<u8>,
        acc: u64,
        n: u32,
    }
    impl BitW {
        fn put(&mut self, v: u64, n: u32) {
            self.acc |= v << self.n;
            self.n += n;
            while self.n >= 8 {
                self.out.push(self.acc as u8);
                self.acc >>= 8;
                self.n -= 8;
            }
        }
        /// A Huffman code, most significant bit first.
        fn code(&mut self, c: u32, len: u32) {
            self.put((c.reverse_bits() >> (32 - len)) as u64, len)
        }
        fn finish(mut self) -> Vec<u8> {
            if self.n > 0 {
                self.out.push(self.acc as u8);
            }
            self.out
        }
    }

    /// A final fixed-Huffman block of `1 + 258·matches` zeros.
    fn zeros_stream(matches: usize) -> Vec<u8> {
        let mut w = BitW::default();
        w.put(1, 1);
        w.put(1, 2);
        w.code(0x30, 8); // literal 0
        for _ in 0..matches {
            w.code(0xC5, 8); // length 258
            w.code(0, 5); // distance 1
        }
        w.code(0, 7); // end of block
        w.finish()
    }

    #[test]
    fn inflate_is_bounded_by_its_buffer() {
        let s = zeros_stream(1000);
        let n = 1 + 258 * 1000;
        let mut out = vec![1u8; n];
        assert_eq!(inflate(&s[..], &mut out, false), Ok(n));
        assert!(out.iter().all(|v| *v == 0));
        let mut short = vec![0u8; n - 1];
        assert_eq!(inflate(&s[..], &mut short, false), Err(Error::TooLong));
        assert_eq!(inflate(&s[..], &mut short, true), Ok(n - 1));
        let mut long = vec![0u8; n + 1];
        assert_eq!(inflate(&s[..], &mut long, false), Err(Error::TooShort(n)));
        assert_eq!(inflate(&s[..], &mut long, true), Ok(n));
        assert_eq!(
            inflate(&s[..s.len() / 2], &mut out, false),
            Err(Error::Truncated)
        );
        // A stored block, then a fixed one.
        let mut st = vec![0u8, 3, 0, !3, 0xFF, b'a', b'b', b'c'];
        st.extend(zeros_stream(0));
        let mut out = [9u8; 4];
        assert_eq!(inflate(&st[..], &mut out, false), Ok(4));
        assert_eq!(&out, b"abc\0");
        assert!(matches!(
            inflate(&[0x07][..], &mut out, false),
            Err(Error::Corrupt(_))
        ));
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
    }

    #[test]
    fn a_stream_of_zeros_is_refused_at_the_first_byte_past_the_buffer() {
        // 2^30 zeros from 6.7 MB of deflate, into a 1 kB buffer: refused at once, read only
        // as far as the buffer (and one chunk) needs.
        let s = zeros_stream((1 << 30) / 258);
        struct Counting<'a>(&'a [u8], usize);
        impl Read for Counting<'_> {
            fn read(&mut self, b: &mut [u8]) -> std::io::Result<usize> {
                let n = self.0.read(b)?;
                self.1 += n;
                Ok(n)
            }
        }
        let mut r = Counting(&s, 0);
        let mut out = vec![0u8; 1024];
        assert_eq!(inflate(&mut r, &mut out, false), Err(Error::TooLong));
        assert!(r.1 <= CHUNK, "read {} bytes", r.1);
        // Trailing bytes after the end of a stream are not the stream's.
        let mut t = zeros_stream(3);
        t.extend([0xFF; 10]);
        let mut out = vec![0u8; 1 + 3 * 258];
        assert_eq!(inflate(&t[..], &mut out, false), Ok(out.len()));
    }
}
