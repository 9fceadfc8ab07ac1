"""Planning with the predictor: costs in the model's own terms and the cross-entropy method."""
