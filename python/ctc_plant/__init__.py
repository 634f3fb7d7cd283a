"""The plant end of a ctc control loop, in Python.

What every Python plant needs to take part in a loop the Rust controller
runs, written once (the Rust side is `shared/src/sample.rs`,
`shared/src/transport/` and `plant/src/serve.rs`):

* `samples`: the state and command samples as ctypes structures with the
  Rust layout and iceoryx2 type names;
* `identity`: the loop identity (structure, model parameters, their hash)
  and how two ends' parameters differ;
* `link`: the loop's four iceoryx2 services, open-then-create with the
  identity, refusing another scenario;
* `loop`: the periodic loop with the sequence discipline (lockstep,
  realtime deadlines, late, stale and safe commands, outages, the end of a
  run) around a driver with `read_state` / `apply_command` /
  `constraint_drift`;
* `report`: the trajectory CSV and the report in the Rust plant's schema;
* `description`: a scenario as `ctc plant-description` gives it, for
  plants that do not parse scenarios themselves;
* `cli`: the command-line skeleton and exit codes every plant shares;
* `mujoco`: a plant simulated by MuJoCo (`python -m ctc_plant.mujoco`).

A hardware driver is a class with the three driver methods given to
`cli.run` (see `docs/drivers.md`).
"""

EXIT_DONE = 0
EXIT_RUNTIME = 1
EXIT_BAD_INPUT = 2
EXIT_REFUSED = 3
EXIT_NO_PEER = 4
