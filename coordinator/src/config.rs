//! A run's configuration file: `hmas_runconfig` (shared with the Python module), re-exported
//! under the coordinator's own path.

pub use hmas_runconfig::*;
