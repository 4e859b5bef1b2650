"""Filter step costs (landmark and pose filters, RANSAC) and pose errors, offline."""
