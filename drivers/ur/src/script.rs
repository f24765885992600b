//! The URScript program this project sends to the controller (`external_control.urscript`):
//! it connects back to the PC's reverse interface and servoj's every setpoint it reads.

/// The program's first line, by which a controller (the twin's) knows it.
pub const MARKER: &str = "# guqin external control 1";
/// The primary interface, which runs a program sent to it (URCL's headless mode).
pub const PRIMARY_PORT: u16 = 30001;
const TEMPLATE: &str = include_str!("external_control.urscript");

/// Where the program connects back to and how it servos.
#[derive(Debug, Clone, PartialEq)]
pub struct Program {
    pub host: String,
    pub port: u16,
    /// servoj's lookahead, s ([0.03, 0.2]).
    pub lookahead_s: f64,
    /// servoj's gain ([100, 2000]).
    pub gain: f64,
    /// The wait for the first message, s.
    pub first_timeout_s: f64,
}

impl Program {
    /// The program's text, ready to send (it ends with a newline).
    pub fn text(&self) -> String {
        TEMPLATE
            .replace("{{HOST}}", &self.host)
            .replace("{{PORT}}", &self.port.to_string())
            .replace("{{LOOKAHEAD}}", &format!("{:.3}", self.lookahead_s.clamp(0.03, 0.2)))
            .replace("{{GAIN}}", &format!("{:.0}", self.gain.clamp(100.0, 2000.0)))
            .replace("{{FIRST_TIMEOUT}}", &format!("{:.3}", self.first_timeout_s))
    }

    /// The program `text` is this project's, with what it was made from; None for any other.
    pub fn recognise(text: &str) -> Option<Program> {
        if !text.starts_with(MARKER) {
            return None;
        }
        let line = text.lines().find(|l| l.trim_start().starts_with("if not socket_open(\""))?;
        let args = line.split_once("socket_open(\"")?.1;
        let (host, rest) = args.split_once('"')?;
        let port = rest.trim_start_matches(',').trim().split(',').next()?.trim().parse().ok()?;
        let number = |key: &str| -> Option<f64> {
            let l = text.lines().find(|l| l.contains(key))?;
            l.split_once(key)?.1.split([',', ')']).next()?.trim().parse().ok()
        };
        let p = Program {
            host: host.to_owned(),
            port,
            lookahead_s: number("lookahead_time=")?,
            gain: number("gain=")?,
            first_timeout_s: text.lines().find_map(|l| l.trim().strip_prefix("timeout = ")?.parse().ok())?,
        };
        (p.text() == text).then_some(p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_program_is_recognised_and_no_other() {
        let p =
            Program { host: "127.0.0.1".into(), port: 45123, lookahead_s: 0.03, gain: 2000.0, first_timeout_s: 1.0 };
        let text = p.text();
        assert!(text.contains("socket_open(\"127.0.0.1\", 45123"));
        assert_eq!(Program::recognise(&text), Some(p));
        assert_eq!(Program::recognise(&text.replace("stopj(4.0)", "")), None, "an edited program is not ours");
        assert_eq!(Program::recognise("def prog():\n  movej([0,0,0,0,0,0])\nend\n"), None);
    }
}
