//! shoal-recorder: Zenoh to MCAP, and MCAP back to Zenoh. (Being built.)
