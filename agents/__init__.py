"""Learning on top of the control stack: residual policies and imitation (extra ``rl``)."""
