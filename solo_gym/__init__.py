"""Solo-12 in MuJoCo as a Gymnasium environment, with the paper's MPC stack as an option."""
