"""One palette for the page and the recording: a thing has the same colour in both.

RGB, 0-255. The start cube is blue, the goal green, the cube as carried (planned or
simulated) orange; an invalid placement turns red.
"""

START = (50, 120, 230)
GOAL = (60, 190, 90)
CARRIED = (250, 170, 30)
INVALID = (225, 35, 35)
TABLE = (205, 180, 140)
OBSTACLE = (150, 150, 160)
PHASES = {
    "approach": (40, 160, 200),
    "close": (40, 200, 160),
    "lift": (230, 120, 40),
    "set_down": (230, 120, 40),
    "release": (200, 160, 40),
    "retreat": (160, 100, 200),
}
"""The hands' paths of the task's phases but the carry (drawn as the carried cube's trail)."""
TREES = ((40, 110, 230), (235, 120, 30))
"""The planner's trees: tree 0 (grown from the start) blue, tree 1 (from the goal) orange."""
