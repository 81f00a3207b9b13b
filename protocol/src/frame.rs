//! Length-prefixed framing: `u32` little-endian payload length, then the payload.

use crate::error::ProtocolError;

/// Largest payload accepted (bytes). The largest message is far smaller.
pub const MAX_PAYLOAD: usize = 512;

/// Largest frame: length prefix and payload.
pub const MAX_FRAME: usize = 4 + MAX_PAYLOAD;

/// Accumulates bytes from a stream and yields complete payloads. Fed at most
/// [`MAX_FRAME`] bytes between calls to [`FrameDecoder::next_payload`] (as
/// [`crate::session::Connection::handle_bytes`] does), it never holds more
/// than `2 × MAX_FRAME` bytes and never grows its buffer.
#[derive(Debug, Default)]
pub struct FrameDecoder {
    buf: Vec<u8>,
}

impl FrameDecoder {
    /// New, empty.
    pub fn new() -> Self {
        Self {
            buf: Vec::with_capacity(2 * MAX_FRAME),
        }
    }

    /// Bytes held, waiting for the rest of their frame.
    pub fn buffered(&self) -> usize {
        self.buf.len()
    }

    /// Capacity of the buffer (bytes), for the memory-bound tests.
    pub fn capacity(&self) -> usize {
        self.buf.capacity()
    }

    /// Append received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    /// The next complete payload: `Ok(None)` if more bytes are needed.
    ///
    /// # Errors
    /// [`ProtocolError::FrameTooLarge`] or [`ProtocolError::EmptyFrame`]; the
    /// stream cannot be resynchronised after either, so the connection must close.
    pub fn next_payload(&mut self) -> Result<Option<Vec<u8>>, ProtocolError> {
        if self.buf.len() < 4 {
            return Ok(None);
        }
        let len = u32::from_le_bytes([self.buf[0], self.buf[1], self.buf[2], self.buf[3]]);
        if len == 0 {
            return Err(ProtocolError::EmptyFrame);
        }
        if len as usize > MAX_PAYLOAD {
            return Err(ProtocolError::FrameTooLarge {
                len,
                max: MAX_PAYLOAD,
            });
        }
        let end = 4 + len as usize;
        if self.buf.len() < end {
            return Ok(None);
        }
        let payload = self.buf[4..end].to_vec();
        self.buf.drain(..end);
        Ok(Some(payload))
    }
}

/// Prefix `payload` with its length.
///
/// # Panics
/// Never for payloads built by this crate (all ≤ [`MAX_PAYLOAD`]).
pub fn encode(payload: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(4 + payload.len());
    out.extend_from_slice(&(payload.len() as u32).to_le_bytes());
    out.extend_from_slice(payload);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_and_joined_frames() {
        let mut d = FrameDecoder::new();
        let mut bytes = encode(b"abc");
        bytes.extend(encode(b"de"));
        d.push(&bytes[..2]);
        assert_eq!(d.next_payload().unwrap(), None);
        d.push(&bytes[2..5]);
        assert_eq!(d.next_payload().unwrap(), None);
        d.push(&bytes[5..]);
        assert_eq!(d.next_payload().unwrap().unwrap(), b"abc");
        assert_eq!(d.next_payload().unwrap().unwrap(), b"de");
        assert_eq!(d.next_payload().unwrap(), None);
    }

    #[test]
    fn oversized_and_empty_are_errors() {
        let mut d = FrameDecoder::new();
        d.push(&u32::MAX.to_le_bytes());
        assert!(matches!(
            d.next_payload(),
            Err(ProtocolError::FrameTooLarge { .. })
        ));
        let mut d = FrameDecoder::new();
        d.push(&[0, 0, 0, 0]);
        assert_eq!(d.next_payload(), Err(ProtocolError::EmptyFrame));
    }
}
