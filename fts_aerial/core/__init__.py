"""Pure maths of fts_aerial (numpy only, no ROS).

Parameters, SO(3), plant (2)-(8), blade damage (Remark 2), FTDO (9)-(16), controllers (24),
(35)-(37), estimator maths and metrics.
"""
