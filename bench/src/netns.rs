//! Two hosts on one machine: network namespaces joined by a veth pair
//! (`ip netns`, as root), for the zenoh loop's benchmark rows and tests.
//! Host A (the plant) is [`ADDRESS_A`], host B (the controller) [`ADDRESS_B`].

use std::process::Command;
use std::sync::atomic::{AtomicU64, Ordering};

pub const ADDRESS_A: &str = "10.77.0.1";
pub const ADDRESS_B: &str = "10.77.0.2";

/// The two namespaces; removed when dropped.
pub struct Hosts {
    pub a: String,
    pub b: String,
    veth_a: String,
}

fn ip(args: &[&str]) -> Result<(), String> {
    let out = Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| format!("`ip` (iproute2) is needed for two hosts: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "ip {}: {} (two hosts need root and network namespaces)",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

impl Hosts {
    pub fn new() -> Result<Self, String> {
        static NEXT: AtomicU64 = AtomicU64::new(0);
        // Interface names have at most 15 bytes.
        let id = format!(
            "{}{}",
            std::process::id() % 100_000,
            NEXT.fetch_add(1, Ordering::Relaxed)
        );
        let hosts = Hosts {
            a: format!("ctcA{id}"),
            b: format!("ctcB{id}"),
            veth_a: format!("va{id}"),
        };
        let veth_b = format!("vb{id}");
        // From here on, a failure removes what was made (Drop).
        ip(&["netns", "add", &hosts.a])?;
        ip(&["netns", "add", &hosts.b])?;
        ip(&[
            "link",
            "add",
            &hosts.veth_a,
            "type",
            "veth",
            "peer",
            "name",
            &veth_b,
        ])?;
        ip(&["link", "set", &hosts.veth_a, "netns", &hosts.a])?;
        ip(&["link", "set", &veth_b, "netns", &hosts.b])?;
        for (ns, dev, address) in [
            (&hosts.a, &hosts.veth_a, ADDRESS_A),
            (&hosts.b, &veth_b, ADDRESS_B),
        ] {
            ip(&[
                "-n",
                ns,
                "addr",
                "add",
                &format!("{address}/24"),
                "dev",
                dev,
            ])?;
            ip(&["-n", ns, "link", "set", dev, "up"])?;
            ip(&["-n", ns, "link", "set", "lo", "up"])?;
        }
        Ok(hosts)
    }

    /// Takes the link down (a partition) or up again.
    pub fn link(&self, up: bool) -> Result<(), String> {
        let state = if up { "up" } else { "down" };
        ip(&["-n", &self.a, "link", "set", &self.veth_a, state])
    }

    /// A command that runs `program` in host `ns` (`self.a` or `self.b`).
    pub fn command(ns: &str, program: &std::path::Path) -> Command {
        let mut c = Command::new("ip");
        c.args(["netns", "exec", ns]).arg(program);
        c
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        for ns in [&self.a, &self.b] {
            let _ = Command::new("ip").args(["netns", "del", ns]).status();
        }
    }
}
