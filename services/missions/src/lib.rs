//! shoal-missions (being built)
pub mod control;
