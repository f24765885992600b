//! The reverse interface: the PC serves it, the controller's program connects back and reads
//! one 32-byte message per controller step (URCL `control/reverse_interface.cpp`).

use std::io::{self, Read, Write};

/// Joint values travel as int32 of rad x 1e6 (URCL MULT_JOINTSTATE).
pub const MULT_JOINTSTATE: f64 = 1e6;
pub const MESSAGE_LEN: usize = 32;
/// The read timeout URCL sends with each servoj message, ms.
pub const READ_TIMEOUT_MS: i32 = 20;
/// URCL clamps a realtime mode's read timeout to at most this, ms.
pub const MAX_READ_TIMEOUT_MS: i32 = 200;

/// What the program does with a message (URCL `comm/control_mode.h`; the subset used here).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ControlMode {
    /// Stop the arm and end the program.
    Stopped,
    /// Hold still, keep reading.
    Idle,
    /// Servo to the message's joints.
    Servoj,
}

impl ControlMode {
    pub fn code(self) -> i32 {
        match self {
            ControlMode::Stopped => -2,
            ControlMode::Idle => 0,
            ControlMode::Servoj => 1,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Message {
    pub read_timeout_ms: i32,
    pub q: [f64; 6],
    pub mode: ControlMode,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ReverseError {
    #[error("control mode {0} is not one this program knows")]
    UnknownMode(i32),
    #[error("read timeout {0} ms is outside 1..={MAX_READ_TIMEOUT_MS} ms")]
    Timeout(i32),
}

impl Message {
    pub fn encode(&self) -> [u8; MESSAGE_LEN] {
        let mut words = [0i32; 8];
        words[0] = self.read_timeout_ms;
        for (w, q) in words[1..7].iter_mut().zip(self.q) {
            *w = (q * MULT_JOINTSTATE).round() as i32;
        }
        words[7] = self.mode.code();
        let mut out = [0u8; MESSAGE_LEN];
        for (chunk, w) in out.chunks_exact_mut(4).zip(words) {
            chunk.copy_from_slice(&w.to_be_bytes());
        }
        out
    }

    pub fn decode(b: &[u8; MESSAGE_LEN]) -> Result<Message, ReverseError> {
        let w: [i32; 8] = std::array::from_fn(|i| i32::from_be_bytes(b[i * 4..i * 4 + 4].try_into().expect("4 bytes")));
        let mode = match w[7] {
            -2 => ControlMode::Stopped,
            0 => ControlMode::Idle,
            1 => ControlMode::Servoj,
            m => return Err(ReverseError::UnknownMode(m)),
        };
        if mode != ControlMode::Stopped && !(1..=MAX_READ_TIMEOUT_MS).contains(&w[0]) {
            return Err(ReverseError::Timeout(w[0]));
        }
        Ok(Message { read_timeout_ms: w[0], q: std::array::from_fn(|i| f64::from(w[i + 1]) / MULT_JOINTSTATE), mode })
    }

    pub fn write(&self, w: &mut impl Write) -> io::Result<()> {
        w.write_all(&self.encode())
    }

    /// Reads one message; an io error (a timeout among them) or a message that does not decode.
    pub fn read(r: &mut impl Read) -> io::Result<Result<Message, ReverseError>> {
        let mut b = [0u8; MESSAGE_LEN];
        r.read_exact(&mut b)?;
        Ok(Message::decode(&b))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_message_is_eight_big_endian_words_with_joints_in_micro_radians() {
        let m = Message { read_timeout_ms: 20, q: [1.0, -0.5, 0.0, 2.5, 0.000_001, -6.0], mode: ControlMode::Servoj };
        let b = m.encode();
        assert_eq!(&b[..4], &20i32.to_be_bytes());
        assert_eq!(&b[4..8], &1_000_000i32.to_be_bytes());
        assert_eq!(&b[28..], &1i32.to_be_bytes());
        let back = Message::decode(&b).unwrap();
        for (a, b) in back.q.iter().zip(m.q) {
            assert!((a - b).abs() <= 0.5e-6);
        }
        let mut bad = b;
        bad[28..].copy_from_slice(&7i32.to_be_bytes());
        assert_eq!(Message::decode(&bad), Err(ReverseError::UnknownMode(7)));
        bad[28..].copy_from_slice(&1i32.to_be_bytes());
        bad[..4].copy_from_slice(&0i32.to_be_bytes());
        assert_eq!(Message::decode(&bad), Err(ReverseError::Timeout(0)));
    }
}
