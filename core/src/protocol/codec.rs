//! Wire format: JSON objects `{"schema": N, "type": "...", ...fields}` for control messages, and
//! `GQB1 | u32 header length | JSON header | payload` for binary data. Decoding never panics.

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Version of every message layout; bump it when a field changes meaning.
pub const SCHEMA_VERSION: u32 = 1;
const BINARY_MAGIC: &[u8; 4] = b"GQB1";

/// A JSON control message with its `type` tag.
pub trait Message: Serialize + DeserializeOwned {
    const TYPE: &'static str;
}

/// Binary bulk data (PCM, images) with a JSON header.
pub trait BinaryMessage: Sized {
    fn to_bytes(&self) -> Vec<u8>;
    fn from_bytes(bytes: &[u8]) -> Result<Self, DecodeError>;
}

#[derive(Debug, Error, Clone, PartialEq)]
pub enum DecodeError {
    #[error("not a JSON object: {0}")]
    NotJson(String),
    #[error("message has schema {found}, this build reads schema {expected}")]
    Schema { found: u32, expected: u32 },
    #[error("expected a {expected} message, got {found:?}")]
    WrongType { expected: &'static str, found: String },
    #[error("{kind} message does not match its layout: {detail}")]
    Invalid { kind: &'static str, detail: String },
    #[error("binary frame: {0}")]
    Binary(String),
    #[error("binary payload: {0}")]
    Payload(String),
}

/// The fields every JSON message starts with.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub schema: u32,
    #[serde(rename = "type")]
    pub kind: String,
}

#[derive(Serialize)]
struct Outgoing<'a, M> {
    schema: u32,
    #[serde(rename = "type")]
    kind: &'static str,
    #[serde(flatten)]
    body: &'a M,
}

pub fn encode<M: Message>(msg: &M) -> Vec<u8> {
    serde_json::to_vec(&Outgoing { schema: SCHEMA_VERSION, kind: M::TYPE, body: msg })
        .expect("message types serialize to JSON")
}

/// Reads the header of any JSON message.
pub fn peek(bytes: &[u8]) -> Result<Header, DecodeError> {
    serde_json::from_slice(bytes).map_err(|e| DecodeError::NotJson(e.to_string()))
}

pub fn decode<M: Message>(bytes: &[u8]) -> Result<M, DecodeError> {
    let header = peek(bytes)?;
    check(&header, M::TYPE)?;
    serde_json::from_slice(bytes).map_err(|e| DecodeError::Invalid { kind: M::TYPE, detail: e.to_string() })
}

fn check(header: &Header, expected: &'static str) -> Result<(), DecodeError> {
    if header.schema != SCHEMA_VERSION {
        return Err(DecodeError::Schema { found: header.schema, expected: SCHEMA_VERSION });
    }
    if header.kind != expected {
        return Err(DecodeError::WrongType { expected, found: header.kind.clone() });
    }
    Ok(())
}

pub(crate) fn encode_binary<H: Message>(header: &H, payload: &[&[u8]]) -> Vec<u8> {
    let json = encode(header);
    let len = u32::try_from(json.len()).expect("headers are small");
    let total: usize = payload.iter().map(|p| p.len()).sum();
    let mut out = Vec::with_capacity(8 + json.len() + total);
    out.extend_from_slice(BINARY_MAGIC);
    out.extend_from_slice(&len.to_le_bytes());
    out.extend_from_slice(&json);
    payload.iter().for_each(|p| out.extend_from_slice(p));
    out
}

/// Splits a binary frame into its JSON header bytes and its payload.
pub fn split_binary(bytes: &[u8]) -> Result<(&[u8], &[u8]), DecodeError> {
    let rest = bytes.strip_prefix(BINARY_MAGIC).ok_or_else(|| DecodeError::Binary("missing GQB1 magic".into()))?;
    if rest.len() < 4 {
        return Err(DecodeError::Binary("truncated before the header length".into()));
    }
    let (len, rest) = rest.split_at(4);
    let len = u32::from_le_bytes(len.try_into().expect("4 bytes")) as usize;
    if rest.len() < len {
        return Err(DecodeError::Binary(format!("header of {len} bytes, only {} present", rest.len())));
    }
    Ok(rest.split_at(len))
}

pub(crate) fn decode_binary<H: Message>(bytes: &[u8]) -> Result<(H, &[u8]), DecodeError> {
    let (header, payload) = split_binary(bytes)?;
    Ok((decode(header)?, payload))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::Stamp;
    use crate::geometry::GuqinGeometry;
    use crate::instrument::StringId;
    use crate::protocol::messages::*;
    use crate::protocol::{Node, Side};
    use crate::rig::Rig;

    #[test]
    fn json_messages_round_trip_with_schema_and_type() {
        let ev = AcousticEvent {
            t_on_ns: Stamp(123),
            kind: AcousticKind::Slide,
            string: Some(StringId::new(4).unwrap()),
            f0_hz: 98.1,
            confidence: 0.9,
            loudness_dbfs: -20.0,
            snr_db: 40.0,
        };
        let bytes = encode(&ev);
        let v: serde_json::Value = serde_json::from_slice(&bytes).unwrap();
        assert_eq!(v["schema"], 1);
        assert_eq!(v["type"], "acoustic_event");
        assert_eq!(v["string"], 4);
        assert_eq!(v["kind"], "slide");
        assert_eq!(decode::<AcousticEvent>(&bytes).unwrap(), ev);
        // Recorded before a slide was heard as an event: an onset.
        let mut old = v.clone();
        old.as_object_mut().unwrap().remove("kind");
        let old = decode::<AcousticEvent>(&serde_json::to_vec(&old).unwrap()).unwrap();
        assert_eq!(old.kind, AcousticKind::Onset);

        let ack = ScheduleAck { node: Node::ArmLeft, schedule_id: 7, window: None, refused: None };
        assert_eq!(decode::<ScheduleAck>(&encode(&ack)).unwrap(), ack);
        let refused = ScheduleAck { refused: Some("the left arm's trajectory: it has no samples".into()), ..ack };
        assert_eq!(decode::<ScheduleAck>(&encode(&refused)).unwrap(), refused);
        let e = ArmEvent {
            side: Side::Right,
            t_ns: Stamp(5),
            event: Some(3),
            kind: ArmEventKind::GatedOut { reason: "late".into() },
        };
        assert_eq!(decode::<ArmEvent>(&encode(&e)).unwrap(), e);

        let rig = Rig::default_rig().unwrap();
        let g = GuqinGeometry::nominal(&rig.guqin.model, rig.guqin.pose);
        assert_eq!(decode::<GuqinGeometry>(&encode(&g)).unwrap(), g);
    }

    #[test]
    fn decode_errors_are_typed() {
        assert!(matches!(decode::<ClockTick>(b"\xff\x00garbage"), Err(DecodeError::NotJson(_))));
        assert!(matches!(decode::<ClockTick>(b"[1,2]"), Err(DecodeError::NotJson(_))));
        assert!(matches!(
            decode::<ClockTick>(br#"{"schema":2,"type":"clock_tick","seq":1,"t_ns":2}"#),
            Err(DecodeError::Schema { found: 2, expected: 1 })
        ));
        assert!(matches!(
            decode::<ClockTick>(br#"{"schema":1,"type":"arm_state"}"#),
            Err(DecodeError::WrongType { .. })
        ));
        assert!(matches!(
            decode::<ClockTick>(br#"{"schema":1,"type":"clock_tick","seq":"x"}"#),
            Err(DecodeError::Invalid { .. })
        ));
        assert!(matches!(
            decode::<AcousticEvent>(
                br#"{"schema":1,"type":"acoustic_event","t_on_ns":1,"string":9,"f0_hz":1,"confidence":1,"loudness_dbfs":1,"snr_db":1}"#
            ),
            Err(DecodeError::Invalid { .. })
        ));
    }

    #[test]
    fn binary_frames_round_trip_and_refuse_truncation() {
        let f = PcmFrame {
            header: PcmHeader { sample_rate: 48_000, start_sample: 480, t_ns: Stamp(10_000_000), count: 3 },
            samples: vec![-1, 0, 32767],
        };
        let bytes = f.to_bytes();
        assert_eq!(PcmFrame::from_bytes(&bytes).unwrap(), f);
        let (h, _) = split_binary(&bytes).unwrap();
        assert_eq!(peek(h).unwrap().kind, "pcm_frame");
        for cut in [0, 3, 6, 10, bytes.len() - 1] {
            assert!(PcmFrame::from_bytes(&bytes[..cut]).is_err(), "cut at {cut}");
        }
        assert!(PcmFrame::from_bytes(b"not a frame").is_err());

        let rig = Rig::default_rig().unwrap();
        let r = RgbdFrame { t_ns: Stamp(1), camera: rig.camera, color_png: vec![1, 2, 3], depth_png: vec![4, 5] };
        assert_eq!(RgbdFrame::from_bytes(&r.to_bytes()).unwrap(), r);
        assert!(RgbdFrame::from_bytes(&r.to_bytes()[..20]).is_err());
        let o = VisionOverlay { t_ns: Stamp(2), png: vec![7; 9] };
        assert_eq!(VisionOverlay::from_bytes(&o.to_bytes()).unwrap(), o);
        assert!(VisionOverlay::from_bytes(&o.to_bytes()[..o.to_bytes().len() - 1]).is_err());
    }

    #[test]
    fn every_message_type_is_distinct() {
        let mut seen = std::collections::HashSet::new();
        assert!(MESSAGE_TYPES.iter().all(|t| seen.insert(*t)));
    }
}
