//! shoal-missions: The mission executor: swim, turn, goto, stop, fleet missions, e-stop. (Being built.)
