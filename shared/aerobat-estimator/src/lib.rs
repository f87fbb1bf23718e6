//! # aerobat-estimator (under construction)
