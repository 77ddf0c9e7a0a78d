"""The WAM as data and math: one record per model, kinematics, dynamics, transmission, frames."""
