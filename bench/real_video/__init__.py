"""The detector and the filters on real video clips (needs `make detector`)."""
