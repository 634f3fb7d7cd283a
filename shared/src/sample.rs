//! The fixed-size samples the plant and the controller exchange through
//! iceoryx2 zero-copy publish/subscribe. `#[repr(C)]`, no pointers, no
//! implicit padding (checked at compile time), a fixed capacity with the
//! actual sizes carried in the sample.

use iceoryx2::prelude::*;

pub use crate::capacity::{MAX_L, MAX_M, MAX_N};

/// Plant status carried in every state.
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlantStatus {
    Running = 0,
    /// The run is over: the controller should exit.
    Finished = 1,
}

/// What the controller did with a state.
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CommandStatus {
    Ok = 0,
    Singular = 1,
    NotConverged = 2,
    /// The state was not usable (non-finite, wrong size, out of bounds).
    RejectedInput = 3,
    /// The solver produced a non-finite result.
    SolverFailure = 4,
    /// The controller is stopping (SIGINT/SIGTERM): no more commands follow.
    Shutdown = 5,
}

impl CommandStatus {
    pub fn from_code(code: u32) -> Option<Self> {
        use CommandStatus::*;
        [
            Ok,
            Singular,
            NotConverged,
            RejectedInput,
            SolverFailure,
            Shutdown,
        ]
        .into_iter()
        .find(|s| *s as u32 == code)
    }

    pub fn key(self) -> &'static str {
        match self {
            CommandStatus::Ok => "ok",
            CommandStatus::Singular => "singular",
            CommandStatus::NotConverged => "not-converged",
            CommandStatus::RejectedInput => "rejected-input",
            CommandStatus::SolverFailure => "solver-failure",
            CommandStatus::Shutdown => "shutdown",
        }
    }
}

impl PlantStatus {
    pub fn from_code(code: u32) -> Option<Self> {
        [PlantStatus::Running, PlantStatus::Finished]
            .into_iter()
            .find(|s| *s as u32 == code)
    }
}

/// The measured state of the plant at one sample.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("ctc::StateSample.v2")]
pub struct StateSample {
    /// Sample index i (t = i h).
    pub seq: u64,
    /// Plant time (s).
    pub t: f64,
    /// CLOCK_MONOTONIC when the plant sent it (ns).
    pub sent_ns: u64,
    /// Number of valid entries in q and qd.
    pub n: u32,
    /// A `PlantStatus` code.
    pub status: u32,
    /// Geometric constraints and inputs of the plant's model.
    pub m: u32,
    pub l: u32,
    pub q: [f64; MAX_N],
    pub qd: [f64; MAX_N],
}

/// The controller's answer to one state.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("ctc::CommandSample.v2")]
pub struct CommandSample {
    /// The `seq` of the state this command answers.
    pub seq: u64,
    /// Time the controller spent in its step (ns).
    pub compute_ns: u64,
    /// Number of valid entries in u: 0 when the status is not `Ok`.
    pub l: u32,
    /// A `CommandStatus` code.
    pub status: u32,
    pub iterations: u32,
    pub rank: u32,
    pub residual: f64,
    pub condition: f64,
    pub u: [f64; MAX_L],
}

// No implicit padding: the sizes are the sums of the field sizes.
const _: () = assert!(std::mem::size_of::<StateSample>() == 8 * 3 + 4 * 4 + 8 * 2 * MAX_N);
const _: () = assert!(std::mem::size_of::<CommandSample>() == 8 * 2 + 4 * 4 + 8 * 2 + 8 * MAX_L);

impl StateSample {
    pub const EMPTY: StateSample = StateSample {
        seq: 0,
        t: 0.0,
        sent_ns: 0,
        n: 0,
        status: PlantStatus::Running as u32,
        m: 0,
        l: 0,
        q: [0.0; MAX_N],
        qd: [0.0; MAX_N],
    };
}

impl CommandSample {
    pub const EMPTY: CommandSample = CommandSample {
        seq: 0,
        compute_ns: 0,
        l: 0,
        status: CommandStatus::Ok as u32,
        iterations: 0,
        rank: 0,
        residual: 0.0,
        condition: 0.0,
        u: [0.0; MAX_L],
    };
}

/// `ctc_samples.h` as this build generated it from the types above
/// (shared/build.rs, into `OUT_DIR`): the samples for C and C++ drivers.
/// `ctc header` prints it; the repository's `include/ctc_samples.h` is that
/// output, and `tests/tests/c_header.rs` fails when it is stale.
pub const C_HEADER: &str = include_str!(concat!(env!("OUT_DIR"), "/ctc_samples.h"));
