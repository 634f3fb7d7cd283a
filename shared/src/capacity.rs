//! The largest machine one plant and one controller binary serve. Samples,
//! measurements and commands are sized by these; scenarios beyond them are
//! refused on load.

/// Descriptor coordinates n.
pub const MAX_N: usize = 32;
/// Geometric constraints m.
pub const MAX_M: usize = 16;
/// Inputs l (and servo constraints: the paper's tasks have as many as inputs).
pub const MAX_L: usize = 8;
