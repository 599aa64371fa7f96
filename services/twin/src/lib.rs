//! shoal-twin-service: The twin service: one shoal-twin model per fish, stepped in lockstep with the servo samples on Zenoh. (Being built.)
