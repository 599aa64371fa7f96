//! shoal-kit: what every shoal service, the binary and the test rig do the
//! same way on Zenoh, written once.
//!
//! - [`query`]: ask a queryable with a deadline, optionally retrying while no
//!   queryable has answered yet (declarations propagate asynchronously: a
//!   service that has just started may not have heard of its peer's
//!   queryable), and read a refusal in shoal's one shape,
//!   `{"error", "field"?, "status", "instead"?}` ([`Refusal`]).
//!
//! The rest of the kit lives in the contract crate, which has no Zenoh: the
//! clock (`shoal_proto::now_s`), durable atomic files and secret files
//! (`shoal_proto::files`), percentiles (`shoal_proto::stats`). The Zenoh
//! session arguments are the binary's (`shoal`'s `zenoh_args`): only it
//! opens sessions.

pub mod query;

pub use query::{query, query_json, QueryError, Refusal, Retry};
