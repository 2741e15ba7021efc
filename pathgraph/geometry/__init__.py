"""The robot and its geometry: the model and its limits, paths q(s), scenes, collision checking, motion
bounds for continuous certificates, inverse kinematics, tasks and planning problems."""
