//! The handshake of a zenoh loop: zenoh has no service attributes, so the
//! plant answers a query on `ctc/<loop>/handshake` and decides there, as
//! iceoryx2's service does when the second end opens it: the structure must
//! match, other model parameters only with the controller's
//! `--allow-model-mismatch`, and one controller at a time.
//!
//! A session id is only what a peer says it is, so the controller also
//! sends a secret it drew at random: the query reaches the plant's
//! queryable only (with TLS, only the plant's role may declare one) and no
//! one but the plant receives its commands, so the secret in each
//! command's attachment shows that the command is from the controller the
//! plant took. Asking again with the same session id but another secret is
//! another controller ("taken").
//!
//! The messages are lines of text (`key value`), so that a Python or C peer
//! can speak them.

use crate::transport::LoopIdentity;

const HELLO: &str = "ctc-hello 2";
const WELCOME: &str = "ctc-welcome 1";

/// A session id as 32 hex digits.
pub fn hex(id: &[u8; 16]) -> String {
    id.iter().map(|b| format!("{b:02x}")).collect()
}

pub fn unhex(text: &str) -> Option<[u8; 16]> {
    if text.len() != 32 {
        return None;
    }
    let mut out = [0u8; 16];
    for (i, byte) in out.iter_mut().enumerate() {
        *byte = u8::from_str_radix(text.get(2 * i..2 * i + 2)?, 16).ok()?;
    }
    Some(out)
}

/// A random 128-bit secret (the controller's, for its handshake).
pub fn random_secret() -> std::io::Result<[u8; 16]> {
    use std::io::Read as _;
    let mut secret = [0u8; 16];
    std::fs::File::open("/dev/urandom")?.read_exact(&mut secret)?;
    Ok(secret)
}

/// The controller the plant took: its session id and its secret.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Peer {
    pub zid: [u8; 16],
    pub key: [u8; 16],
}

/// The controller's query: who it is and what it believes.
#[derive(Clone, Debug, PartialEq)]
pub struct Hello {
    pub sender: [u8; 16],
    /// The secret its commands will carry.
    pub secret: [u8; 16],
    pub entries: Vec<(String, String)>,
    pub parameters: String,
    pub hash: String,
    pub allow_model_mismatch: bool,
}

/// The plant's answer when it takes the controller.
#[derive(Clone, Debug, PartialEq)]
pub struct Welcome {
    pub sender: [u8; 16],
    pub parameters: String,
    pub hash: String,
}

/// Why the plant did not take a controller.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Refusal {
    /// Another structure (model, coordinates, sizes, h).
    Identity(String),
    /// Other model parameters, and the controller did not allow that.
    Model(String),
    /// The plant already has a controller.
    Taken,
    /// Not a handshake message.
    Malformed(String),
}

impl Refusal {
    pub fn to_text(&self) -> String {
        match self {
            Refusal::Identity(d) => format!("identity {d}"),
            Refusal::Model(d) => format!("model {d}"),
            Refusal::Taken => "taken".to_string(),
            Refusal::Malformed(d) => format!("malformed {d}"),
        }
    }

    pub fn parse(text: &str) -> Refusal {
        let (kind, detail) = text.split_once(' ').unwrap_or((text, ""));
        match kind {
            "identity" => Refusal::Identity(detail.to_string()),
            "model" => Refusal::Model(detail.to_string()),
            "taken" => Refusal::Taken,
            _ => Refusal::Malformed(text.to_string()),
        }
    }
}

impl Hello {
    pub fn of(identity: &LoopIdentity, sender: [u8; 16], secret: [u8; 16]) -> Self {
        Hello {
            sender,
            secret,
            entries: identity
                .entries
                .iter()
                .map(|(k, v)| (k.to_string(), v.clone()))
                .collect(),
            parameters: identity.parameter_list(),
            hash: identity.parameter_hash.clone(),
            allow_model_mismatch: identity.allow_model_mismatch,
        }
    }

    pub fn to_text(&self) -> String {
        let mut out = format!(
            "{HELLO}\nzid {}\nsecret {}\n",
            hex(&self.sender),
            hex(&self.secret)
        );
        for (k, v) in &self.entries {
            out.push_str(&format!("entry {k}={v}\n"));
        }
        out.push_str(&format!(
            "parameters {}\nhash {}\nallow {}\n",
            self.parameters, self.hash, self.allow_model_mismatch
        ));
        out
    }

    pub fn parse(text: &str) -> Result<Self, Refusal> {
        let malformed = |what: &str| Refusal::Malformed(what.to_string());
        let mut lines = text.lines();
        if lines.next() != Some(HELLO) {
            return Err(malformed("not a ctc-hello 2"));
        }
        let mut hello = Hello {
            sender: [0; 16],
            secret: [0; 16],
            entries: Vec::new(),
            parameters: String::new(),
            hash: String::new(),
            allow_model_mismatch: false,
        };
        let (mut has_sender, mut has_secret) = (false, false);
        for line in lines {
            let (key, value) = line.split_once(' ').unwrap_or((line, ""));
            match key {
                "zid" => {
                    hello.sender = unhex(value).ok_or_else(|| malformed("zid"))?;
                    has_sender = true;
                }
                "secret" => {
                    hello.secret = unhex(value).ok_or_else(|| malformed("secret"))?;
                    has_secret = true;
                }
                "entry" => {
                    let (k, v) = value.split_once('=').ok_or_else(|| malformed("entry"))?;
                    hello.entries.push((k.to_string(), v.to_string()));
                }
                "parameters" => hello.parameters = value.to_string(),
                "hash" => hello.hash = value.to_string(),
                "allow" => hello.allow_model_mismatch = value == "true",
                _ => return Err(malformed(line)),
            }
        }
        if !has_sender {
            return Err(malformed("no zid"));
        }
        if !has_secret {
            return Err(malformed("no secret"));
        }
        Ok(hello)
    }
}

impl Welcome {
    pub fn of(identity: &LoopIdentity, sender: [u8; 16]) -> Self {
        Welcome {
            sender,
            parameters: identity.parameter_list(),
            hash: identity.parameter_hash.clone(),
        }
    }

    pub fn to_text(&self) -> String {
        format!(
            "{WELCOME}\nzid {}\nparameters {}\nhash {}\n",
            hex(&self.sender),
            self.parameters,
            self.hash
        )
    }

    pub fn parse(text: &str) -> Option<Self> {
        let mut lines = text.lines();
        if lines.next() != Some(WELCOME) {
            return None;
        }
        let mut welcome = Welcome {
            sender: [0; 16],
            parameters: String::new(),
            hash: String::new(),
        };
        let mut has_sender = false;
        for line in lines {
            let (key, value) = line.split_once(' ').unwrap_or((line, ""));
            match key {
                "zid" => {
                    welcome.sender = unhex(value)?;
                    has_sender = true;
                }
                "parameters" => welcome.parameters = value.to_string(),
                "hash" => welcome.hash = value.to_string(),
                _ => return None,
            }
        }
        has_sender.then_some(welcome)
    }
}

/// The plant's decision on a controller's hello, given who it already
/// serves: the accepted parameter differences, or why not.
pub fn judge(
    ours: &LoopIdentity,
    hello: &Hello,
    serving: Option<Peer>,
) -> Result<Vec<String>, Refusal> {
    if serving.is_some_and(|s| s.zid != hello.sender || s.key != hello.secret) {
        return Err(Refusal::Taken);
    }
    let structure = ours.structure_differences(|key| {
        hello
            .entries
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    });
    if !structure.is_empty() {
        return Err(Refusal::Identity(structure.join(", ")));
    }
    let model = ours.differences(&hello.parameters, Some(&hello.hash));
    if !model.is_empty() && !hello.allow_model_mismatch {
        return Err(Refusal::Model(model.join(", ")));
    }
    Ok(model)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn identity(h: &str, mass: &str) -> LoopIdentity {
        LoopIdentity {
            entries: vec![("model", "chain".to_string()), ("h", h.to_string())],
            parameters: vec![("model.m1".to_string(), mass.to_string())],
            parameter_hash: format!("{:016x}", super::super::wire::fnv1a(mass.as_bytes())),
            allow_model_mismatch: false,
        }
    }

    #[test]
    fn the_plant_takes_one_matching_controller_and_names_what_differs() {
        let plant = identity("0.001", "1");
        let hello = Hello::of(&identity("0.001", "1"), [1; 16], [7; 16]);
        let parsed = Hello::parse(&hello.to_text()).expect("parses");
        assert_eq!(parsed, hello);
        assert_eq!(judge(&plant, &parsed, None), Ok(Vec::new()));
        // The same controller asking again is still welcome; another is
        // not, nor one that says it is the same but has another secret.
        let serving = |zid, key| Some(Peer { zid, key });
        assert_eq!(
            judge(&plant, &parsed, serving([1; 16], [7; 16])),
            Ok(Vec::new())
        );
        assert_eq!(
            judge(&plant, &parsed, serving([2; 16], [7; 16])),
            Err(Refusal::Taken)
        );
        assert_eq!(
            judge(&plant, &parsed, serving([1; 16], [8; 16])),
            Err(Refusal::Taken)
        );

        let other_h = Hello::of(&identity("0.002", "1"), [1; 16], [7; 16]);
        match judge(&plant, &other_h, None) {
            Err(Refusal::Identity(d)) => assert!(d.contains("h is 0.002 there, 0.001 here"), "{d}"),
            other => panic!("{other:?}"),
        }
        let heavier = Hello::of(&identity("0.001", "3"), [1; 16], [7; 16]);
        match judge(&plant, &heavier, None) {
            Err(Refusal::Model(d)) => assert!(d.contains("model.m1 is 3 there, 1 here"), "{d}"),
            other => panic!("{other:?}"),
        }
        let allowed = Hello::of(
            &identity("0.001", "3").allowing_model_mismatch(true),
            [1; 16],
            [7; 16],
        );
        assert_eq!(judge(&plant, &allowed, None).map(|d| d.len()), Ok(1));

        for refusal in [Refusal::Taken, Refusal::Model("x is 1".into())] {
            assert_eq!(Refusal::parse(&refusal.to_text()), refusal);
        }
        let welcome = Welcome::of(&plant, [9; 16]);
        assert_eq!(Welcome::parse(&welcome.to_text()), Some(welcome));
        assert!(Hello::parse("GET / HTTP/1.1").is_err());
        assert!(Hello::parse("ctc-hello 2\nzid 12\n").is_err());
        // A hello without its secret is not taken.
        let no_secret = hello
            .to_text()
            .replace(&format!("secret {}\n", hex(&[7; 16])), "");
        assert_eq!(
            Hello::parse(&no_secret),
            Err(Refusal::Malformed("no secret".into()))
        );
        assert_ne!(random_secret().expect("/dev/urandom"), [0; 16]);
    }
}
