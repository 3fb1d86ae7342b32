"""The paper's control stack for Solo-12 (Léziart et al., RA-L 2022).

Nothing here imports MuJoCo or ``solo_gym``: the stack takes a measured state and a
velocity command and returns joint targets and feed-forward torques.
"""
