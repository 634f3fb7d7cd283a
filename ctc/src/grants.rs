//! What `ctc run` takes from the machine when the command line does not say:
//! the two processes pinned to two cores when the process may use two,
//! SCHED_FIFO when the machine grants it (tried on a thread of ctc's own
//! first), and every idle CPU kept out of deep idle states
//! (`/dev/cpu_dma_latency` held at 0 by ctc for the run) when it may
//! write the file. Each can be declined (`--no-pin`, `--no-rt`,
//! `--no-latency-hold`) and is overridden by `--cores` and `--rt-priority`;
//! the summary says what was used and why the rest was not. On this 2-vCPU
//! VM the thinnest loop missed 7 to 10 times more deadlines without the
//! latency hold, and with pinning and SCHED_FIFO the loop was at the
//! machine's floor (BENCHMARKS.md, "Defaults").

use std::fs::File;

/// The SCHED_FIFO priority taken when granted (below the kernel's own
/// threads at 99, above everything a desktop or CI machine runs).
pub const DEFAULT_RT_PRIORITY: i32 = 80;

/// What the user declined.
#[derive(Clone, Copy, Debug, Default)]
pub struct Declined {
    pub pin: bool,
    pub rt: bool,
    pub latency_hold: bool,
}

/// What a launch uses, and a line per choice for the summary.
#[derive(Debug)]
pub struct Grants {
    pub cores: Option<(usize, usize)>,
    pub rt_priority: Option<i32>,
    /// Held open for the run: the kernel drops the request when it closes.
    pub latency_hold: Option<File>,
    pub notes: Vec<String>,
}

/// The CPUs this process may run on, in order.
fn allowed_cpus() -> Vec<usize> {
    // SAFETY: a zeroed cpu_set_t filled by the kernel for the calling thread.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            return Vec::new();
        }
        (0..libc::CPU_SETSIZE as usize)
            .filter(|c| libc::CPU_ISSET(*c, &set))
            .collect()
    }
}

/// Whether SCHED_FIFO at `priority` is granted: tried on a thread of ours
/// that ends at once (the launcher itself stays as it is).
fn fifo_granted(priority: i32) -> Result<(), String> {
    std::thread::spawn(move || ctc_shared::rt::set_fifo(priority))
        .join()
        .unwrap_or_else(|_| Err("the probe thread panicked".into()))
}

/// Takes what the machine grants, given what the command line said.
pub fn take(declined: Declined, cores: Option<(usize, usize)>, rt_priority: Option<i32>) -> Grants {
    let mut notes = Vec::new();
    let cores = match (cores, declined.pin) {
        (Some((p, c)), _) => {
            notes.push(format!(
                "plant on core {p}, controller on core {c} (--cores)"
            ));
            Some((p, c))
        }
        (None, true) => {
            notes.push("not pinned (--no-pin)".into());
            None
        }
        (None, false) => match allowed_cpus()[..] {
            [p, c, ..] => {
                notes.push(format!(
                    "plant on core {p}, controller on core {c} (the first two this process may use; --no-pin declines)"
                ));
                Some((p, c))
            }
            _ => {
                notes.push("not pinned: this process may use one core only".into());
                None
            }
        },
    };
    let rt_priority = match (rt_priority, declined.rt) {
        (Some(p), _) => {
            notes.push(format!("SCHED_FIFO {p} (--rt-priority)"));
            Some(p)
        }
        (None, true) => {
            notes.push("no SCHED_FIFO (--no-rt)".into());
            None
        }
        (None, false) => match fifo_granted(DEFAULT_RT_PRIORITY) {
            Ok(()) => {
                notes.push(format!(
                    "SCHED_FIFO {DEFAULT_RT_PRIORITY} with mlockall (granted here; --no-rt declines)"
                ));
                Some(DEFAULT_RT_PRIORITY)
            }
            Err(e) => {
                notes.push(format!(
                    "no SCHED_FIFO: not granted ({e}); run as root or raise RLIMIT_RTPRIO (`ctc doctor`)"
                ));
                None
            }
        },
    };
    let latency_hold = if declined.latency_hold {
        notes.push("idle CPUs may halt (--no-latency-hold)".into());
        None
    } else {
        match ctc_shared::rt::limit_cpu_exit_latency(0) {
            Ok(file) => {
                notes.push(format!(
                    "{} held at 0 for the run: idle CPUs poll (--no-latency-hold declines)",
                    ctc_shared::rt::CPU_LATENCY_FILE
                ));
                Some(file)
            }
            Err(e) => {
                notes.push(format!("idle CPUs may halt: {e}"));
                None
            }
        }
    };
    Grants {
        cores,
        rt_priority,
        latency_hold,
        notes,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn what_the_command_line_says_wins_and_declined_grants_are_not_taken() {
        let g = take(
            Declined {
                pin: true,
                rt: true,
                latency_hold: true,
            },
            None,
            None,
        );
        assert_eq!((g.cores, g.rt_priority), (None, None));
        assert!(g.latency_hold.is_none());
        assert_eq!(g.notes.len(), 3, "{:?}", g.notes);
        let g = take(Declined::default(), Some((1, 0)), Some(42));
        assert_eq!((g.cores, g.rt_priority), (Some((1, 0)), Some(42)));
        assert!(g.notes[0].contains("--cores") && g.notes[1].contains("--rt-priority"));
    }

    #[test]
    fn the_default_pins_to_two_cores_this_process_may_use() {
        let allowed = allowed_cpus();
        let g = take(
            Declined {
                rt: true,
                latency_hold: true,
                ..Declined::default()
            },
            None,
            None,
        );
        match allowed[..] {
            [p, c, ..] => assert_eq!(g.cores, Some((p, c))),
            _ => assert_eq!(g.cores, None),
        }
    }
}
