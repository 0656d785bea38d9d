//! Text output lines of the MCU benches, built without `core::fmt` (keeps the image small and
//! the harness cheap): a tag byte, then space-separated decimal and 16-digit hex fields, ended
//! by `\n` and a NUL (for semihosting `SYS_WRITE0`). Used on the MCU and on the host (which
//! produces the same lines for the comparison).

/// Longest line, terminators included: the estimator's `S` line (15 hex fields) is ~290.
const CAP: usize = 352;

/// A text line built without `core::fmt` (keeps the image small and the harness cheap).
pub struct Line {
    buf: [u8; CAP],
    len: usize,
}

impl Line {
    pub fn new(tag: u8) -> Self {
        let mut l = Line {
            buf: [0; CAP],
            len: 0,
        };
        l.byte(tag);
        l
    }
    fn byte(&mut self, b: u8) {
        if self.len < self.buf.len() - 2 {
            self.buf[self.len] = b;
            self.len += 1;
        }
    }
    pub fn dec(&mut self, mut v: u64) -> &mut Self {
        self.byte(b' ');
        let mut d = [0u8; 20];
        let mut n = 0;
        loop {
            d[n] = b'0' + (v % 10) as u8;
            n += 1;
            v /= 10;
            if v == 0 {
                break;
            }
        }
        for i in (0..n).rev() {
            self.byte(d[i]);
        }
        self
    }
    pub fn hex(&mut self, v: u64) -> &mut Self {
        self.byte(b' ');
        for i in (0..16).rev() {
            self.byte(b"0123456789abcdef"[((v >> (4 * i)) & 0xf) as usize]);
        }
        self
    }
    /// The line with `\n` and a NUL terminator (for semihosting SYS_WRITE0).
    pub fn finish(&mut self) -> &[u8] {
        self.buf[self.len] = b'\n';
        self.buf[self.len + 1] = 0;
        &self.buf[..self.len + 2]
    }
}
