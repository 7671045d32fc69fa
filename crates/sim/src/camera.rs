//! The downward camera: ray casting into the relief, lights, turbid water.
