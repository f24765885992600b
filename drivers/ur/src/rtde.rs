//! RTDE (Real-Time Data Exchange, TCP 30004): package framing, the package types of protocol v2
//! in both directions and the recipes' variable types. Pure; `client` and the twin's controller
//! speak it.
//!
//! Every package is `u16 size` (the 3 header bytes included), `u8 type`, payload, big-endian
//! (URCL `rtde/package_header.h`, PYRTDE `serialize.py`).

use std::io::{self, Read, Write};

pub const PORT: u16 = 30004;
pub const PROTOCOL_VERSION: u16 = 2;
const HEADER: usize = 3;

pub const REQUEST_PROTOCOL_VERSION: u8 = b'V';
pub const GET_URCONTROL_VERSION: u8 = b'v';
pub const TEXT_MESSAGE: u8 = b'M';
pub const DATA_PACKAGE: u8 = b'U';
pub const SETUP_OUTPUTS: u8 = b'O';
pub const SETUP_INPUTS: u8 = b'I';
pub const START: u8 = b'S';
pub const PAUSE: u8 = b'P';

/// What the controller answers in a recipe slot for a name it does not know.
pub const NOT_FOUND: &str = "NOT_FOUND";
/// ... and for an input another client (or a fieldbus) already writes.
pub const IN_USE: &str = "IN_USE";

#[derive(Debug, thiserror::Error)]
pub enum RtdeError {
    #[error("{0}")]
    Io(#[from] io::Error),
    #[error("package size {0} is shorter than its 3-byte header")]
    ShortSize(u16),
    #[error("package type {kind:?}: payload of {len} bytes, expected {expected}")]
    WrongSize { kind: char, len: usize, expected: String },
    #[error("unknown package type {0:#04x}")]
    UnknownType(u8),
    #[error("package type {0:?} is not sent in this direction")]
    WrongDirection(char),
    #[error("text in a package is not UTF-8")]
    NotUtf8,
    #[error("unknown variable type {0:?}")]
    UnknownVarType(String),
    #[error("data package of recipe {got}, expected recipe {expected}")]
    WrongRecipe { got: u8, expected: u8 },
}

/// The variable types a recipe names (PYRTDE `serialize.py`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VarType {
    Bool,
    Uint8,
    Uint32,
    Uint64,
    Int32,
    Double,
    Vector3d,
    Vector6d,
    Vector6Int32,
    Vector6Uint32,
}

impl VarType {
    const ALL: [(VarType, &'static str, usize); 10] = [
        (VarType::Bool, "BOOL", 1),
        (VarType::Uint8, "UINT8", 1),
        (VarType::Uint32, "UINT32", 4),
        (VarType::Uint64, "UINT64", 8),
        (VarType::Int32, "INT32", 4),
        (VarType::Double, "DOUBLE", 8),
        (VarType::Vector3d, "VECTOR3D", 24),
        (VarType::Vector6d, "VECTOR6D", 48),
        (VarType::Vector6Int32, "VECTOR6INT32", 24),
        (VarType::Vector6Uint32, "VECTOR6UINT32", 24),
    ];

    fn entry(self) -> (VarType, &'static str, usize) {
        Self::ALL.into_iter().find(|e| e.0 == self).expect("every type is tabled")
    }
    pub fn name(self) -> &'static str {
        self.entry().1
    }
    pub fn size(self) -> usize {
        self.entry().2
    }
    pub fn parse(name: &str) -> Result<VarType, RtdeError> {
        Self::ALL.into_iter().find(|e| e.1 == name).map(|e| e.0).ok_or_else(|| RtdeError::UnknownVarType(name.into()))
    }
}

/// One field of a data package.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    Bool(bool),
    Uint8(u8),
    Uint32(u32),
    Uint64(u64),
    Int32(i32),
    Double(f64),
    Vector3d([f64; 3]),
    Vector6d([f64; 6]),
    Vector6Int32([i32; 6]),
    Vector6Uint32([u32; 6]),
}

impl Value {
    /// The zero of `t`.
    pub fn zero(t: VarType) -> Value {
        match t {
            VarType::Bool => Value::Bool(false),
            VarType::Uint8 => Value::Uint8(0),
            VarType::Uint32 => Value::Uint32(0),
            VarType::Uint64 => Value::Uint64(0),
            VarType::Int32 => Value::Int32(0),
            VarType::Double => Value::Double(0.0),
            VarType::Vector3d => Value::Vector3d([0.0; 3]),
            VarType::Vector6d => Value::Vector6d([0.0; 6]),
            VarType::Vector6Int32 => Value::Vector6Int32([0; 6]),
            VarType::Vector6Uint32 => Value::Vector6Uint32([0; 6]),
        }
    }

    pub fn var_type(&self) -> VarType {
        match self {
            Value::Bool(_) => VarType::Bool,
            Value::Uint8(_) => VarType::Uint8,
            Value::Uint32(_) => VarType::Uint32,
            Value::Uint64(_) => VarType::Uint64,
            Value::Int32(_) => VarType::Int32,
            Value::Double(_) => VarType::Double,
            Value::Vector3d(_) => VarType::Vector3d,
            Value::Vector6d(_) => VarType::Vector6d,
            Value::Vector6Int32(_) => VarType::Vector6Int32,
            Value::Vector6Uint32(_) => VarType::Vector6Uint32,
        }
    }

    fn write(&self, out: &mut Vec<u8>) {
        match self {
            Value::Bool(b) => out.push(u8::from(*b)),
            Value::Uint8(v) => out.push(*v),
            Value::Uint32(v) => out.extend(v.to_be_bytes()),
            Value::Uint64(v) => out.extend(v.to_be_bytes()),
            Value::Int32(v) => out.extend(v.to_be_bytes()),
            Value::Double(v) => out.extend(v.to_be_bytes()),
            Value::Vector3d(v) => v.iter().for_each(|x| out.extend(x.to_be_bytes())),
            Value::Vector6d(v) => v.iter().for_each(|x| out.extend(x.to_be_bytes())),
            Value::Vector6Int32(v) => v.iter().for_each(|x| out.extend(x.to_be_bytes())),
            Value::Vector6Uint32(v) => v.iter().for_each(|x| out.extend(x.to_be_bytes())),
        }
    }

    /// Reads one value of type `t` off the front of `b` (which holds at least `t.size()` bytes).
    fn read(t: VarType, b: &[u8]) -> Value {
        let f64_at = |i: usize| f64::from_be_bytes(b[i * 8..i * 8 + 8].try_into().expect("8 bytes"));
        let u32_at = |i: usize| u32::from_be_bytes(b[i * 4..i * 4 + 4].try_into().expect("4 bytes"));
        match t {
            VarType::Bool => Value::Bool(b[0] != 0),
            VarType::Uint8 => Value::Uint8(b[0]),
            VarType::Uint32 => Value::Uint32(u32_at(0)),
            VarType::Uint64 => Value::Uint64(u64::from_be_bytes(b[..8].try_into().expect("8 bytes"))),
            VarType::Int32 => Value::Int32(u32_at(0) as i32),
            VarType::Double => Value::Double(f64_at(0)),
            VarType::Vector3d => Value::Vector3d(std::array::from_fn(f64_at)),
            VarType::Vector6d => Value::Vector6d(std::array::from_fn(f64_at)),
            VarType::Vector6Int32 => Value::Vector6Int32(std::array::from_fn(|i| u32_at(i) as i32)),
            VarType::Vector6Uint32 => Value::Vector6Uint32(std::array::from_fn(u32_at)),
        }
    }
}

/// The fields of a data package in recipe order, no padding (URCL `data_package.cpp`).
pub fn encode_fields(values: &[Value]) -> Vec<u8> {
    let mut out = Vec::with_capacity(values.iter().map(|v| v.var_type().size()).sum());
    values.iter().for_each(|v| v.write(&mut out));
    out
}

/// Decodes the fields of a data package against its recipe's types; the size must match.
pub fn decode_fields(types: &[VarType], b: &[u8]) -> Result<Vec<Value>, RtdeError> {
    let expected: usize = types.iter().map(|t| t.size()).sum();
    if b.len() != expected {
        return Err(RtdeError::WrongSize { kind: 'U', len: b.len() + 1, expected: format!("{}", expected + 1) });
    }
    let mut at = 0;
    Ok(types
        .iter()
        .map(|t| {
            let v = Value::read(*t, &b[at..]);
            at += t.size();
            v
        })
        .collect())
}

/// A package from the client to the controller.
#[derive(Debug, Clone, PartialEq)]
pub enum Request {
    ProtocolVersion(u16),
    ControllerVersion,
    SetupOutputs { frequency: f64, names: Vec<String> },
    SetupInputs { names: Vec<String> },
    Start,
    Pause,
    Data { recipe: u8, fields: Vec<u8> },
    Text(TextMessage),
}

/// A package from the controller to the client.
#[derive(Debug, Clone, PartialEq)]
pub enum Reply {
    ProtocolVersion {
        accepted: bool,
    },
    ControllerVersion(Version),
    /// The recipe id and one type name per requested name (`NOT_FOUND`, `IN_USE` among them).
    OutputsSetup {
        recipe: u8,
        types: Vec<String>,
    },
    InputsSetup {
        recipe: u8,
        types: Vec<String>,
    },
    Started {
        accepted: bool,
    },
    Paused {
        accepted: bool,
    },
    Data {
        recipe: u8,
        fields: Vec<u8>,
    },
    Text(TextMessage),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct Version {
    pub major: u32,
    pub minor: u32,
    pub bugfix: u32,
    pub build: u32,
}

impl std::fmt::Display for Version {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(f, "{}.{}.{}.{}", self.major, self.minor, self.bugfix, self.build)
    }
}

/// A text message (v2 layout: length-prefixed message and source, then the level).
#[derive(Debug, Clone, PartialEq)]
pub struct TextMessage {
    pub message: String,
    pub source: String,
    /// 0 exception, 1 error, 2 warning, 3 info.
    pub level: u8,
}

impl TextMessage {
    fn encode(&self, out: &mut Vec<u8>) {
        for s in [&self.message, &self.source] {
            let b = &s.as_bytes()[..s.len().min(255)];
            out.push(b.len() as u8);
            out.extend(b);
        }
        out.push(self.level);
    }
    fn decode(b: &[u8]) -> Result<TextMessage, RtdeError> {
        let short = || RtdeError::WrongSize { kind: 'M', len: b.len() + HEADER, expected: "its lengths".into() };
        let mut at = 0;
        let mut text = || -> Result<String, RtdeError> {
            let n = *b.get(at).ok_or_else(short)? as usize;
            let s = b.get(at + 1..at + 1 + n).ok_or_else(short)?;
            at += 1 + n;
            String::from_utf8(s.to_vec()).map_err(|_| RtdeError::NotUtf8)
        };
        let (message, source) = (text()?, text()?);
        let level = *b.get(at).ok_or_else(short)?;
        Ok(TextMessage { message, source, level })
    }
}

fn text(b: &[u8]) -> Result<&str, RtdeError> {
    std::str::from_utf8(b).map_err(|_| RtdeError::NotUtf8)
}

/// Names joined by commas; an empty last name (a trailing comma, as ur_rtde sends) is dropped.
fn names(b: &[u8]) -> Result<Vec<String>, RtdeError> {
    let mut n: Vec<String> = text(b)?.split(',').map(str::to_owned).collect();
    if n.last().is_some_and(String::is_empty) {
        n.pop();
    }
    Ok(n)
}

fn exact<const N: usize>(kind: u8, b: &[u8]) -> Result<[u8; N], RtdeError> {
    b.try_into().map_err(|_| RtdeError::WrongSize {
        kind: kind as char,
        len: b.len() + HEADER,
        expected: format!("{}", N + HEADER),
    })
}

fn recipe_types(kind: u8, b: &[u8]) -> Result<(u8, Vec<String>), RtdeError> {
    let (&recipe, rest) = b.split_first().ok_or(RtdeError::WrongSize {
        kind: kind as char,
        len: HEADER,
        expected: "at least 4".into(),
    })?;
    Ok((recipe, names(rest)?))
}

fn data(b: &[u8]) -> Result<(u8, Vec<u8>), RtdeError> {
    let (&recipe, rest) =
        b.split_first().ok_or(RtdeError::WrongSize { kind: 'U', len: HEADER, expected: "at least 4".into() })?;
    Ok((recipe, rest.to_vec()))
}

impl Request {
    pub fn kind(&self) -> u8 {
        match self {
            Request::ProtocolVersion(_) => REQUEST_PROTOCOL_VERSION,
            Request::ControllerVersion => GET_URCONTROL_VERSION,
            Request::SetupOutputs { .. } => SETUP_OUTPUTS,
            Request::SetupInputs { .. } => SETUP_INPUTS,
            Request::Start => START,
            Request::Pause => PAUSE,
            Request::Data { .. } => DATA_PACKAGE,
            Request::Text(_) => TEXT_MESSAGE,
        }
    }

    pub fn payload(&self) -> Vec<u8> {
        let mut out = Vec::new();
        match self {
            Request::ProtocolVersion(v) => out.extend(v.to_be_bytes()),
            Request::ControllerVersion | Request::Start | Request::Pause => {}
            Request::SetupOutputs { frequency, names } => {
                out.extend(frequency.to_be_bytes());
                out.extend(names.join(",").as_bytes());
            }
            Request::SetupInputs { names } => out.extend(names.join(",").as_bytes()),
            Request::Data { recipe, fields } => {
                out.push(*recipe);
                out.extend(fields);
            }
            Request::Text(t) => t.encode(&mut out),
        }
        out
    }

    pub fn decode(kind: u8, b: &[u8]) -> Result<Request, RtdeError> {
        Ok(match kind {
            REQUEST_PROTOCOL_VERSION => Request::ProtocolVersion(u16::from_be_bytes(exact::<2>(kind, b)?)),
            GET_URCONTROL_VERSION => {
                exact::<0>(kind, b)?;
                Request::ControllerVersion
            }
            SETUP_OUTPUTS => {
                if b.len() < 8 {
                    return Err(RtdeError::WrongSize {
                        kind: 'O',
                        len: b.len() + HEADER,
                        expected: "at least 11".into(),
                    });
                }
                let frequency = f64::from_be_bytes(b[..8].try_into().expect("8 bytes"));
                Request::SetupOutputs { frequency, names: names(&b[8..])? }
            }
            SETUP_INPUTS => Request::SetupInputs { names: names(b)? },
            START => {
                exact::<0>(kind, b)?;
                Request::Start
            }
            PAUSE => {
                exact::<0>(kind, b)?;
                Request::Pause
            }
            DATA_PACKAGE => {
                let (recipe, fields) = data(b)?;
                Request::Data { recipe, fields }
            }
            TEXT_MESSAGE => Request::Text(TextMessage::decode(b)?),
            other => return Err(RtdeError::UnknownType(other)),
        })
    }
}

impl Reply {
    pub fn kind(&self) -> u8 {
        match self {
            Reply::ProtocolVersion { .. } => REQUEST_PROTOCOL_VERSION,
            Reply::ControllerVersion(_) => GET_URCONTROL_VERSION,
            Reply::OutputsSetup { .. } => SETUP_OUTPUTS,
            Reply::InputsSetup { .. } => SETUP_INPUTS,
            Reply::Started { .. } => START,
            Reply::Paused { .. } => PAUSE,
            Reply::Data { .. } => DATA_PACKAGE,
            Reply::Text(_) => TEXT_MESSAGE,
        }
    }

    pub fn payload(&self) -> Vec<u8> {
        let mut out = Vec::new();
        match self {
            Reply::ProtocolVersion { accepted } | Reply::Started { accepted } | Reply::Paused { accepted } => {
                out.push(u8::from(*accepted))
            }
            Reply::ControllerVersion(v) => {
                [v.major, v.minor, v.bugfix, v.build].iter().for_each(|x| out.extend(x.to_be_bytes()))
            }
            Reply::OutputsSetup { recipe, types } | Reply::InputsSetup { recipe, types } => {
                out.push(*recipe);
                out.extend(types.join(",").as_bytes());
            }
            Reply::Data { recipe, fields } => {
                out.push(*recipe);
                out.extend(fields);
            }
            Reply::Text(t) => t.encode(&mut out),
        }
        out
    }

    pub fn decode(kind: u8, b: &[u8]) -> Result<Reply, RtdeError> {
        let flag = |b: &[u8]| exact::<1>(kind, b).map(|[x]| x != 0);
        Ok(match kind {
            REQUEST_PROTOCOL_VERSION => Reply::ProtocolVersion { accepted: flag(b)? },
            GET_URCONTROL_VERSION => {
                let w = exact::<16>(kind, b)?;
                let at = |i: usize| u32::from_be_bytes(w[i * 4..i * 4 + 4].try_into().expect("4 bytes"));
                Reply::ControllerVersion(Version { major: at(0), minor: at(1), bugfix: at(2), build: at(3) })
            }
            SETUP_OUTPUTS => {
                let (recipe, types) = recipe_types(kind, b)?;
                Reply::OutputsSetup { recipe, types }
            }
            SETUP_INPUTS => {
                let (recipe, types) = recipe_types(kind, b)?;
                Reply::InputsSetup { recipe, types }
            }
            START => Reply::Started { accepted: flag(b)? },
            PAUSE => Reply::Paused { accepted: flag(b)? },
            DATA_PACKAGE => {
                let (recipe, fields) = data(b)?;
                Reply::Data { recipe, fields }
            }
            TEXT_MESSAGE => Reply::Text(TextMessage::decode(b)?),
            other => return Err(RtdeError::UnknownType(other)),
        })
    }
}

/// Frames a package: size, type, payload.
pub fn frame(kind: u8, payload: &[u8]) -> Vec<u8> {
    let size = (payload.len() + HEADER).min(u16::MAX as usize) as u16;
    let mut out = Vec::with_capacity(size as usize);
    out.extend(size.to_be_bytes());
    out.push(kind);
    out.extend(&payload[..size as usize - HEADER]);
    out
}

/// Reads one framed package: its type and payload.
pub fn read_package(r: &mut impl Read) -> Result<(u8, Vec<u8>), RtdeError> {
    let mut head = [0u8; HEADER];
    r.read_exact(&mut head)?;
    let size = u16::from_be_bytes([head[0], head[1]]);
    if (size as usize) < HEADER {
        return Err(RtdeError::ShortSize(size));
    }
    let mut payload = vec![0u8; size as usize - HEADER];
    r.read_exact(&mut payload)?;
    Ok((head[2], payload))
}

pub fn send_request(w: &mut impl Write, r: &Request) -> io::Result<()> {
    w.write_all(&frame(r.kind(), &r.payload()))
}

pub fn send_reply(w: &mut impl Write, r: &Reply) -> io::Result<()> {
    w.write_all(&frame(r.kind(), &r.payload()))
}

/// The output variables a controller of `version` serves, with their types: every output of
/// URCL's `g_type_list` that ur_rtde's default receive recipe asks for, with its version gates,
/// and the registers it adds.
pub fn output_type(name: &str, version: Version) -> Option<VarType> {
    use VarType::*;
    let at_least = |cb3: (u32, u32), e: (u32, u32)| {
        let v = (version.major, version.minor);
        if version.major < 5 { v >= cb3 } else { v >= e }
    };
    let t = match name {
        "timestamp"
        | "actual_execution_time"
        | "speed_scaling"
        | "target_speed_fraction"
        | "actual_momentum"
        | "actual_main_voltage"
        | "actual_robot_voltage"
        | "actual_robot_current"
        | "standard_analog_input0"
        | "standard_analog_input1"
        | "standard_analog_output0"
        | "standard_analog_output1" => Double,
        "target_q"
        | "target_qd"
        | "target_qdd"
        | "target_current"
        | "target_moment"
        | "actual_q"
        | "actual_qd"
        | "actual_current"
        | "joint_control_output"
        | "actual_TCP_pose"
        | "actual_TCP_speed"
        | "actual_TCP_force"
        | "target_TCP_pose"
        | "target_TCP_speed"
        | "joint_temperatures"
        | "actual_joint_voltage"
        | "actual_current_as_torque" => Vector6d,
        "actual_digital_input_bits" | "actual_digital_output_bits" => Uint64,
        "robot_mode" | "safety_mode" => Int32,
        "joint_mode" => Vector6Int32,
        "actual_tool_accelerometer" => Vector3d,
        "runtime_state" | "robot_status_bits" | "safety_status_bits" => Uint32,
        "ft_raw_wrench" if version.major >= 5 && version.minor >= 9 => Vector6d,
        "payload" if at_least((3, 11), (5, 5)) => Double,
        "payload_cog" if at_least((3, 11), (5, 5)) => Vector3d,
        "payload_inertia" if at_least((3, 15), (5, 11)) => Vector6d,
        _ => return register_type(name),
    };
    Some(t)
}

/// `output_int_register_N` and `output_double_register_N`, N in 0..48.
fn register_type(name: &str) -> Option<VarType> {
    let index = |prefix: &str| name.strip_prefix(prefix).and_then(|n| n.parse::<u32>().ok()).filter(|n| *n < 48);
    if index("output_int_register_").is_some() {
        Some(VarType::Int32)
    } else if index("output_double_register_").is_some() {
        Some(VarType::Double)
    } else if index("output_bit_register_").is_some() {
        Some(VarType::Bool)
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn round_trip_request(r: Request) {
        let f = frame(r.kind(), &r.payload());
        let (kind, payload) = read_package(&mut &f[..]).unwrap();
        assert_eq!(Request::decode(kind, &payload).unwrap(), r);
    }

    fn round_trip_reply(r: Reply) {
        let f = frame(r.kind(), &r.payload());
        let (kind, payload) = read_package(&mut &f[..]).unwrap();
        assert_eq!(Reply::decode(kind, &payload).unwrap(), r);
    }

    #[test]
    fn every_package_round_trips() {
        round_trip_request(Request::ProtocolVersion(2));
        round_trip_request(Request::ControllerVersion);
        round_trip_request(Request::SetupOutputs {
            frequency: 125.0,
            names: vec!["timestamp".into(), "actual_q".into()],
        });
        round_trip_request(Request::SetupInputs { names: vec!["input_int_register_0".into()] });
        round_trip_request(Request::Start);
        round_trip_request(Request::Pause);
        round_trip_request(Request::Data { recipe: 1, fields: vec![1, 2, 3] });
        round_trip_request(Request::Text(TextMessage { message: "hi".into(), source: "pc".into(), level: 3 }));
        round_trip_reply(Reply::ProtocolVersion { accepted: true });
        round_trip_reply(Reply::ControllerVersion(Version { major: 3, minor: 15, bugfix: 7, build: 106331 }));
        round_trip_reply(Reply::OutputsSetup { recipe: 1, types: vec!["DOUBLE".into(), "NOT_FOUND".into()] });
        round_trip_reply(Reply::Started { accepted: false });
        round_trip_reply(Reply::Paused { accepted: true });
        round_trip_reply(Reply::Data { recipe: 1, fields: vec![0; 8] });
    }

    #[test]
    fn the_wire_layout_is_the_documented_one() {
        // `V` with version 2: size 5, type 86, 0x0002 (URRTDE `negotiateProtocolVersion`).
        let r = Request::ProtocolVersion(2);
        assert_eq!(frame(r.kind(), &r.payload()), [0, 5, 86, 0, 2]);
        // A setup with ur_rtde's trailing comma names no empty variable.
        let mut p = 125f64.to_be_bytes().to_vec();
        p.extend(b"timestamp,actual_q,");
        assert_eq!(
            Request::decode(b'O', &p).unwrap(),
            Request::SetupOutputs { frequency: 125.0, names: vec!["timestamp".into(), "actual_q".into()] }
        );
    }

    #[test]
    fn fields_decode_in_recipe_order_and_sizes_are_checked() {
        let values = vec![
            Value::Double(1.5),
            Value::Vector6d([1.0, 2.0, 3.0, 4.0, 5.0, 6.0]),
            Value::Int32(-1),
            Value::Uint32(2),
        ];
        let types: Vec<VarType> = values.iter().map(Value::var_type).collect();
        let b = encode_fields(&values);
        assert_eq!(b.len(), 8 + 48 + 4 + 4);
        assert_eq!(decode_fields(&types, &b).unwrap(), values);
        assert!(matches!(decode_fields(&types, &b[1..]), Err(RtdeError::WrongSize { .. })));
    }

    #[test]
    fn garbage_is_an_error_not_a_panic() {
        assert!(matches!(read_package(&mut &[0u8, 2, 86][..]), Err(RtdeError::ShortSize(2))));
        assert!(matches!(read_package(&mut &[0u8, 9, 86, 1][..]), Err(RtdeError::Io(_))));
        assert!(matches!(Request::decode(b'Z', &[]), Err(RtdeError::UnknownType(b'Z'))));
        assert!(matches!(Reply::decode(b'v', &[0; 3]), Err(RtdeError::WrongSize { .. })));
        assert!(matches!(Reply::decode(b'M', &[9, b'a']), Err(RtdeError::WrongSize { .. })));
        assert!(matches!(Reply::decode(b'O', &[1, 0xff]), Err(RtdeError::NotUtf8)));
    }

    #[test]
    fn version_gates_follow_ur_rtde() {
        let cb3 = Version { major: 3, minor: 15, bugfix: 0, build: 0 };
        let old = Version { major: 3, minor: 10, bugfix: 0, build: 0 };
        assert_eq!(output_type("payload", cb3), Some(VarType::Double));
        assert_eq!(output_type("payload", old), None);
        assert_eq!(output_type("ft_raw_wrench", cb3), None);
        assert_eq!(output_type("output_int_register_19", cb3), Some(VarType::Int32));
        assert_eq!(output_type("no_such_thing", cb3), None);
    }
}
