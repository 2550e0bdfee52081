"""gazedrive: attention-guided behavioral cloning for autonomous driving.

Reproduces "Visual Attention for Behavioral Cloning in Autonomous Driving" (Pal, Mohandoss,
Mitra) end to end on Gymnasium's CarRacing: oracle driving, gaze, saliency maps, RoadSal,
AutoTaskSal and three behavioral-cloning drivers, compared offline and in closed loop.
"""

__version__ = "0.1.0"
