"""Synthetic data with its truth: scenarios and recordings, window-level belts, discovery cases."""
