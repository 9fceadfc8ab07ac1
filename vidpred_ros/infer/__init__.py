"""Inference for people: counterfactual predictions of an episode, drawn as pictures and videos."""
