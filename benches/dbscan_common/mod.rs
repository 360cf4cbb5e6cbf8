//! Helpers shared by the DBSCAN benchmark and the scikit-learn comparison test.

pub mod sklearn;
