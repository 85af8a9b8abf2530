//! Scores of segmentations.
