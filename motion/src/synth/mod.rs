//! Synthetic two-person interactions: the project's training and benchmark data.
