//! A thin `tokio_util` codec over the pure frame decoder, for transports that hand over a
//! byte stream (`Framed<SerialStream, FrameCodec>`, `Framed<TcpStream, FrameCodec>`).
//!
//! Frame errors travel with the data as `Ok(Some(Err(FrameError)))`; only IO errors end a
//! stream.

use bytes::{Buf, BytesMut};

use crate::decoder::{DecoderStats, FrameError, Tally, scan};
use crate::frame::{Frame, MAX_FRAME_LEN};

/// Frames in, frames out, over any `AsyncRead + AsyncWrite`.
#[derive(Debug, Clone, Default)]
pub struct FrameCodec {
    tally: Tally,
}

impl FrameCodec {
    /// A codec with zeroed counters.
    pub fn new() -> Self {
        Self::default()
    }

    /// What the decoding side has seen.
    pub fn stats(&self) -> &DecoderStats {
        &self.tally.stats
    }
}

impl tokio_util::codec::Decoder for FrameCodec {
    type Item = Result<Frame, FrameError>;
    type Error = std::io::Error;

    fn decode(&mut self, src: &mut BytesMut) -> Result<Option<Self::Item>, Self::Error> {
        let (drop, out) = self.tally.record(scan(src));
        src.advance(drop);
        if out.is_none() {
            src.reserve(MAX_FRAME_LEN);
        }
        Ok(out)
    }
}

impl tokio_util::codec::Encoder<Frame> for FrameCodec {
    type Error = std::io::Error;

    fn encode(&mut self, frame: Frame, dst: &mut BytesMut) -> Result<(), Self::Error> {
        let mut buf = [0u8; MAX_FRAME_LEN];
        let n = frame
            .encode(&mut buf)
            .map_err(|e| std::io::Error::other(e.to_string()))?;
        dst.extend_from_slice(&buf[..n]);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::{Downlink, Uplink};
    use tokio_util::codec::{Decoder as _, Encoder as _};

    #[test]
    fn decodes_what_it_encodes_behind_garbage() {
        let mut codec = FrameCodec::new();
        let mut buf = BytesMut::from(&b"\x00\x00\xa5junk"[..]);
        let up = Frame::Uplink(Uplink {
            seq: 1,
            ..Uplink::default()
        });
        let down = Frame::Downlink(Downlink {
            seq: 2,
            ..Downlink::default()
        });
        codec.encode(up, &mut buf).unwrap();
        codec.encode(down, &mut buf).unwrap();
        assert_eq!(codec.decode(&mut buf).unwrap(), Some(Ok(up)));
        assert_eq!(codec.decode(&mut buf).unwrap(), Some(Ok(down)));
        assert_eq!(codec.decode(&mut buf).unwrap(), None);
        assert!(buf.is_empty());
        assert_eq!(codec.stats().bytes_skipped, 7);
    }
}
