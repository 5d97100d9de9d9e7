//! Differential-arc wheel odometry (work in progress).
#![forbid(unsafe_code)]
