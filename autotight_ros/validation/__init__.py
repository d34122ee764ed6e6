"""Independent checks of the estimators (share no code with estimators/, sdp/, local/)."""
