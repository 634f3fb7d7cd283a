//! What both ends of a loop must agree on, and how two ends' models differ.

use crate::scenario::Scenario;

/// coordinates, n, m, l, h), which must match, and the model's full
/// parameter set (with its hash), which a controller may accept differing
/// with `--allow-model-mismatch`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LoopIdentity {
    pub entries: Vec<(&'static str, String)>,
    /// `key=value` pairs of the model's parameters, in a fixed order.
    pub parameters: Vec<(String, String)>,
    /// FNV-1a hash of the parameters (hex).
    pub parameter_hash: String,
    /// A controller that accepts a plant with other parameters.
    pub allow_model_mismatch: bool,
}

/// Attribute keys of the model's parameters (iceoryx2 allows 8 attributes per service).
pub(super) const PARAMETERS_KEY: &str = "model-parameters";
pub(super) const HASH_KEY: &str = "model-hash";
pub(super) const ALLOW_KEY: &str = "creator-allows-model-mismatch";
/// iceoryx2's longest attribute value (`MAX_ATTRIBUTE_VALUE_LENGTH`).
pub(super) const ATTRIBUTE_VALUE_BYTES: usize = 256;
/// The last entry of a parameter list cut to fit one attribute value.
pub(super) const TRUNCATED: &str = "(more)";

impl LoopIdentity {
    /// The identity of a controller: the model it believes.
    pub fn of(scenario: &Scenario) -> Self {
        Self::with_model(scenario, &scenario.model)
    }

    /// The identity of a simulated plant: the model it integrates
    /// (`[plant.model]` overrides included).
    pub fn of_plant(scenario: &Scenario) -> Self {
        Self::with_model(scenario, &scenario.plant_model)
    }

    fn with_model(scenario: &Scenario, model: &crate::scenario::ModelSpec) -> Self {
        let sizes = scenario.sizes();
        LoopIdentity {
            entries: vec![
                ("model", scenario.model_kind().to_string()),
                ("coordinates", scenario.coordinate_set().key().to_string()),
                (
                    "sizes",
                    format!("n={},m={},l={}", sizes.n, sizes.m, sizes.l),
                ),
                // Rust prints the shortest representation that reads back exactly.
                ("h", format!("{}", scenario.h)),
            ],
            parameters: model
                .parameters()
                .into_iter()
                .map(|(k, v)| (format!("model.{k}"), format!("{v}")))
                .collect(),
            parameter_hash: format!("{:016x}", model.parameter_hash()),
            allow_model_mismatch: false,
        }
    }

    /// The attributes the creator of a loop's services writes, in order: the
    /// structure (`entries`), the parameters, their hash and whether it
    /// accepts other parameters (only a controller may). A plant written
    /// outside this project announces these (`ctc plant-description`).
    pub fn attributes(&self, role: super::Role) -> Vec<(&'static str, String)> {
        let allow = role == super::Role::Controller && self.allow_model_mismatch;
        let mut out: Vec<(&'static str, String)> =
            self.entries.iter().map(|(k, v)| (*k, v.clone())).collect();
        out.push((PARAMETERS_KEY, self.parameter_string()));
        out.push((HASH_KEY, self.parameter_hash.clone()));
        out.push((ALLOW_KEY, allow.to_string()));
        out
    }

    /// Accept a peer whose model parameters differ (the controller's `--allow-model-mismatch`).
    pub fn allowing_model_mismatch(mut self, allow: bool) -> Self {
        self.allow_model_mismatch = allow;
        self
    }

    /// The parameters as `key=value;...`, at most iceoryx2's 256 bytes of an
    /// attribute value: a model file's list (one entry per mass, length,
    /// spring...) can be longer, and is then cut after the last whole entry
    /// that fits and marked with [`TRUNCATED`]; the hash covers them all.
    pub(super) fn parameter_string(&self) -> String {
        let mut out = String::new();
        for (k, v) in &self.parameters {
            let entry = format!("{}{k}={v}", if out.is_empty() { "" } else { ";" });
            if out.len() + entry.len() + TRUNCATED.len() + 1 > ATTRIBUTE_VALUE_BYTES {
                out.push(';');
                out.push_str(TRUNCATED);
                return out;
            }
            out.push_str(&entry);
        }
        out
    }

    /// All the parameters as `key=value;...` (no length limit: a network
    /// handshake carries them whole).
    #[cfg_attr(not(feature = "zenoh"), allow(dead_code))]
    pub(super) fn parameter_list(&self) -> String {
        let entries: Vec<String> = self
            .parameters
            .iter()
            .map(|(k, v)| format!("{k}={v}"))
            .collect();
        entries.join(";")
    }

    /// The structure entries that differ from a peer's (`key`, value there).
    pub(super) fn structure_differences<'a>(
        &self,
        theirs: impl Fn(&str) -> Option<&'a str>,
    ) -> Vec<String> {
        let mut differences = Vec::new();
        for (key, ours) in &self.entries {
            let value = theirs(key).unwrap_or("(none)");
            if value != ours {
                differences.push(format!("{key} is {value} there, {ours} here"));
            }
        }
        differences
    }

    /// The parameters that differ from a peer's `model-parameters` attribute.
    /// With `their_hash`, the peer's `model-hash`: a peer whose list was cut
    /// ([`TRUNCATED`]) is compared on the entries it lists, and the hash
    /// tells whether the rest differ.
    pub(super) fn differences(&self, theirs: &str, their_hash: Option<&str>) -> Vec<String> {
        let truncated = theirs.ends_with(TRUNCATED);
        let theirs: Vec<(&str, &str)> = theirs
            .split(';')
            .filter_map(|kv| kv.split_once('='))
            .collect();
        let mut out = Vec::new();
        // A key may repeat (a model file's vector entries: `points[1].at`
        // twice): the i-th occurrence here is compared with the i-th there.
        for (i, (key, ours)) in self.parameters.iter().enumerate() {
            let occurrence = self.parameters[..i]
                .iter()
                .filter(|(k, _)| k == key)
                .count();
            match theirs.iter().filter(|(k, _)| k == key).nth(occurrence) {
                Some((_, v)) if v == ours => {}
                Some((_, v)) => out.push(format!("{key} is {v} there, {ours} here")),
                None if truncated => {}
                None => out.push(format!("{key} is absent there, {ours} here")),
            }
        }
        if out.is_empty() && their_hash.is_some_and(|h| h != self.parameter_hash) {
            out.push(format!(
                "parameters beyond the listed ones differ (model-hash {} there, {} here)",
                their_hash.unwrap_or_default(),
                self.parameter_hash
            ));
        }
        for (key, v) in &theirs {
            if !self.parameters.iter().any(|(k, _)| k == key) {
                out.push(format!("{key} is {v} there, absent here"));
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::transport::ipc::attribute;

    /// A model file's parameter list longer than one attribute value is cut
    /// to fit, and a difference beyond the cut shows through the hash.
    #[test]
    fn long_parameter_lists_fit_one_attribute_and_differ_by_hash() {
        let identity = |last: f64| {
            let mut parameters: Vec<(String, String)> = (0..40)
                .map(|i| (format!("model.bar-{i}.mass"), format!("{}", 1.0 + i as f64)))
                .collect();
            parameters.push(("model.spring.k".to_string(), format!("{last}")));
            // A vector entry repeats its key.
            parameters.insert(0, ("model.points[1].at".to_string(), "-1".to_string()));
            parameters.insert(0, ("model.points[1].at".to_string(), "0".to_string()));
            let hash: u64 = (last as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15);
            LoopIdentity {
                entries: Vec::new(),
                parameters,
                parameter_hash: format!("{hash:016x}"),
                allow_model_mismatch: false,
            }
        };
        let (ours, theirs) = (identity(40.0), identity(41.0));
        let listed = theirs.parameter_string();
        assert!(listed.len() <= ATTRIBUTE_VALUE_BYTES, "{}", listed.len());
        assert!(listed.ends_with(TRUNCATED));
        assert!(attribute(PARAMETERS_KEY, &listed).is_ok());
        assert!(ours
            .differences(&ours.parameter_string(), Some(&ours.parameter_hash))
            .is_empty());
        let d = ours.differences(&listed, Some(&theirs.parameter_hash));
        assert_eq!(d.len(), 1, "{d:?}");
        assert!(d[0].contains("model-hash"), "{d:?}");
        // A listed parameter that differs is named.
        let mut other = identity(40.0);
        other.parameters[2].1 = "7".to_string();
        let d = ours.differences(&other.parameter_string(), Some(&other.parameter_hash));
        assert!(
            d[0].contains("model.bar-0.mass is 7 there, 1 here"),
            "{d:?}"
        );
    }
}
