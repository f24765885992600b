//! CDR as ROS 2 writes it (Fast-CDR, plain XCDR1, little endian): the 4-byte encapsulation
//! header, then each primitive aligned to its own size counted from the first byte after it.

/// `00 01 00 00`: CDR little endian, no options.
const HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// A message being written.
pub struct Writer {
    buf: Vec<u8>,
}

impl Default for Writer {
    fn default() -> Self {
        let mut buf = Vec::with_capacity(256);
        buf.extend_from_slice(&HEADER);
        Writer { buf }
    }
}

impl Writer {
    /// The bytes of the message, header included.
    pub fn finish(self) -> Vec<u8> {
        self.buf
    }

    fn align(&mut self, size: usize) {
        let body = self.buf.len() - HEADER.len();
        self.buf.resize(self.buf.len() + (size - body % size) % size, 0);
    }

    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }

    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    pub fn i32(&mut self, v: i32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    pub fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// Its length with the terminating NUL, its bytes, the NUL.
    pub fn string(&mut self, s: &str) {
        self.u32(len32(s.len() + 1));
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }

    /// A sequence's element count.
    pub fn count(&mut self, n: usize) {
        self.u32(len32(n));
    }

    pub fn strings<S: AsRef<str>>(&mut self, v: &[S]) {
        self.count(v.len());
        v.iter().for_each(|s| self.string(s.as_ref()));
    }

    pub fn f64s(&mut self, v: &[f64]) {
        self.count(v.len());
        v.iter().for_each(|x| self.f64(*x));
    }
}

/// CDR lengths are 32-bit; nothing the bridge sends comes near 4 GiB.
fn len32(n: usize) -> u32 {
    u32::try_from(n).unwrap_or(u32::MAX)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_string_is_written_as_ros_2_writes_it() {
        // std_msgs/String "Hello World: 3" as a Jazzy talker put it on the wire.
        let mut w = Writer::default();
        w.string("Hello World: 3");
        let hex: String = w.finish().iter().map(|b| format!("{b:02x}")).collect();
        assert_eq!(hex, "000100000f00000048656c6c6f20576f726c643a203300");
    }

    #[test]
    fn eight_byte_values_align_to_eight_after_the_header() {
        let mut w = Writer::default();
        w.u8(7);
        w.f64(1.0);
        w.u8(1);
        w.u32(2);
        let bytes = w.finish();
        assert_eq!(&bytes[4..5], &[7]);
        assert_eq!(&bytes[5..12], &[0; 7], "padding to offset 8 of the body");
        assert_eq!(&bytes[12..20], &1.0f64.to_le_bytes());
        assert_eq!(&bytes[20..24], &[1, 0, 0, 0]);
        assert_eq!(&bytes[24..28], &2u32.to_le_bytes());
    }
}
