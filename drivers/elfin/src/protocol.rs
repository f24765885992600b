//! Han's command protocol: ASCII messages `Name,p1,...,pn,;`, answered `Name,OK,r1,...,;` or
//! `Name,Fail,ErrorCode,;` (HANS-EN section 1.2). Pure; the driver and the twin's controller
//! speak it.

pub const PORT: u16 = 10003;
/// The longest message either side accepts; more without a `;` is garbage.
pub const MAX_MESSAGE: usize = 4096;

/// Command results and faults the protocol names (HANS-EN section 4).
pub mod code {
    pub const IN_MOTION: i32 = 1009;
    pub const INVALID_COMMAND: i32 = 1010;
    pub const PARAMETER: i32 = 1011;
    pub const FORMAT: i32 = 1012;
    pub const OVER_VELOCITY: i32 = 10003;
    pub const EMERGENCY_STOP: i32 = 10013;
    pub const MASTER: i32 = 20000;
    pub const OVER_JOINT_LIMIT: i32 = 30002;
    /// A PushServoJ that finds no servo running (seen in V5 traces; its meaning is not documented).
    pub const NOT_SERVOING: i32 = 40014;

    /// What a code means, where the protocol says.
    pub fn meaning(c: i32) -> &'static str {
        match c {
            IN_MOTION => "in motion",
            INVALID_COMMAND => "invalid command",
            PARAMETER => "parameter error",
            FORMAT => "format error",
            1021 => "the last same command has not finished",
            10000..=10015 if c == OVER_VELOCITY => "drive fault: over-velocity",
            EMERGENCY_STOP => "drive fault: emergency stop",
            10000..=10015 => "drive fault",
            20000..=20008 => "controller or master fault",
            30000 => "collision",
            OVER_JOINT_LIMIT => "over joint limit",
            30003 => "singularity",
            30001..=30012 => "motion fault",
            NOT_SERVOING => "servo mode not running",
            2000..=2024 => "script error",
            _ => "unknown code",
        }
    }
}

/// ReadCurFSM's standby state: enabled and ready to move (HRIF `RbtFSM`).
pub const FSM_READY: i32 = 33;
pub const FSM_DISABLED: i32 = 24;
pub const FSM_MOVING: i32 = 25;
pub const FSM_EMERGENCY_STOP: i32 = 5;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ProtocolError {
    #[error("message {0:?} does not end with \",;\"")]
    Unterminated(String),
    #[error("message is empty")]
    Empty,
    #[error("message is not ASCII")]
    NotAscii,
    #[error("reply {0:?} is neither OK nor Fail")]
    NoStatus(String),
    #[error("Fail reply {0:?} has no integer error code")]
    NoCode(String),
    #[error("message longer than {MAX_MESSAGE} bytes without a ';'")]
    TooLong,
}

/// One request.
#[derive(Debug, Clone, PartialEq)]
pub struct Request {
    pub name: String,
    pub params: Vec<String>,
}

impl Request {
    pub fn new(name: &str, params: &[String]) -> Request {
        Request { name: name.to_owned(), params: params.to_vec() }
    }

    /// `Name,p1,...,;`
    pub fn encode(&self) -> String {
        let mut s = self.name.clone();
        for p in &self.params {
            s.push(',');
            s.push_str(p);
        }
        s.push_str(",;");
        s
    }

    pub fn parse(msg: &str) -> Result<Request, ProtocolError> {
        let mut fields = fields(msg)?;
        let name = fields.remove(0);
        Ok(Request { name, params: fields })
    }
}

/// One reply.
#[derive(Debug, Clone, PartialEq)]
pub enum Reply {
    Ok { name: String, values: Vec<String> },
    Fail { name: String, code: i32 },
}

impl Reply {
    pub fn encode(&self) -> String {
        match self {
            Reply::Ok { name, values } => Request { name: format!("{name},OK"), params: values.clone() }.encode(),
            Reply::Fail { name, code } => format!("{name},Fail,{code},;"),
        }
    }

    pub fn parse(msg: &str) -> Result<Reply, ProtocolError> {
        let fields = fields(msg)?;
        let name = fields[0].clone();
        match fields.get(1).map(String::as_str) {
            Some("OK") => Ok(Reply::Ok { name, values: fields[2..].to_vec() }),
            Some("Fail") => {
                let code =
                    fields.get(2).and_then(|c| c.parse().ok()).ok_or_else(|| ProtocolError::NoCode(msg.into()))?;
                Ok(Reply::Fail { name, code })
            }
            // HRIF also meets `errorcmd,...`: the controller did not take the message at all.
            _ if name == "errorcmd" => Ok(Reply::Fail { name, code: code::INVALID_COMMAND }),
            _ => Err(ProtocolError::NoStatus(msg.into())),
        }
    }
}

/// The fields of one message, `;` included: `A,b,c,;` -> [A, b, c].
fn fields(msg: &str) -> Result<Vec<String>, ProtocolError> {
    if !msg.is_ascii() {
        return Err(ProtocolError::NotAscii);
    }
    let body = msg.trim().strip_suffix(";").ok_or_else(|| ProtocolError::Unterminated(msg.into()))?;
    let body = body.strip_suffix(',').unwrap_or(body);
    if body.is_empty() {
        return Err(ProtocolError::Empty);
    }
    Ok(body.split(',').map(|f| f.trim().to_owned()).collect())
}

/// Splits complete messages (through their `;`) off the front of `buf`.
pub fn take_messages(buf: &mut Vec<u8>) -> Result<Vec<String>, ProtocolError> {
    let mut out = Vec::new();
    while let Some(end) = buf.iter().position(|b| *b == b';') {
        let msg: Vec<u8> = buf.drain(..=end).collect();
        out.push(String::from_utf8(msg).map_err(|_| ProtocolError::NotAscii)?);
    }
    if buf.len() > MAX_MESSAGE {
        buf.clear();
        return Err(ProtocolError::TooLong);
    }
    Ok(out)
}

/// A number as the protocol writes it.
pub fn number(x: f64) -> String {
    format!("{x:.6}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requests_and_replies_are_the_documented_text() {
        let r = Request::new("PushServoJ", &["0".into(), number(1.5), number(-2.0)]);
        assert_eq!(r.encode(), "PushServoJ,0,1.500000,-2.000000,;");
        assert_eq!(Request::parse(&r.encode()).unwrap(), r);
        assert_eq!(Request::parse("Electrify,;").unwrap(), Request::new("Electrify", &[]));
        let ok = Reply::parse("ReadCurFSM,OK,33,;").unwrap();
        assert_eq!(ok, Reply::Ok { name: "ReadCurFSM".into(), values: vec!["33".into()] });
        assert_eq!(Reply::parse(&ok.encode()).unwrap(), ok);
        assert_eq!(Reply::parse("MoveJ,Fail,30002,;").unwrap(), Reply::Fail { name: "MoveJ".into(), code: 30002 });
        assert_eq!(Reply::parse("GrpEnable,OK,;").unwrap(), Reply::Ok { name: "GrpEnable".into(), values: vec![] });
    }

    #[test]
    fn garbage_is_an_error() {
        assert!(matches!(Reply::parse("ReadCurFSM,OK,33,"), Err(ProtocolError::Unterminated(_))));
        assert!(matches!(Reply::parse(",;"), Err(ProtocolError::Empty)));
        assert!(matches!(Reply::parse("X,maybe,;"), Err(ProtocolError::NoStatus(_))));
        assert!(matches!(Reply::parse("X,Fail,abc,;"), Err(ProtocolError::NoCode(_))));
        assert!(matches!(Reply::parse("X,Fail,;"), Err(ProtocolError::NoCode(_))));
        assert!(matches!(Request::parse("Électrify,;"), Err(ProtocolError::NotAscii)));
    }

    #[test]
    fn messages_are_split_at_their_semicolons() {
        let mut buf = b"A,;B,1,;C,2".to_vec();
        assert_eq!(take_messages(&mut buf).unwrap(), vec!["A,;".to_owned(), "B,1,;".to_owned()]);
        assert_eq!(buf, b"C,2");
        let mut long = vec![b'x'; MAX_MESSAGE + 1];
        assert_eq!(take_messages(&mut long), Err(ProtocolError::TooLong));
    }
}
