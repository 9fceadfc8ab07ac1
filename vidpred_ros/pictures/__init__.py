"""Pictures for people: counterfactual predictions of an episode as labelled GIFs and videos, and the
tiling and palette they are drawn with."""
