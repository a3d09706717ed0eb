"""From wrist-camera images to the planner's oriented cloud: orbit viewpoints, structure
from motion (pycolmap), dense oriented points, clean-up."""
