"""Solo-12's dimensions that several modules of the stack use, each defined once (metres).

A leaf module (it imports nothing), so that the configs (:mod:`controllers.config`,
:mod:`controllers.footholds`) and the robot model (:mod:`controllers.robot`) can all take them.
"""

# The foot sphere's radius: the URDF's FOOT frame is its centre, this far above the contact point
# (stance heights, lever arms and h_ref add it; the MuJoCo foot geoms have this radius).
FOOT_RADIUS = 0.0155
