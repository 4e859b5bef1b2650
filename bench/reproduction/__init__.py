"""The paper's offline reproduction and the studies behind docs/results/."""
