"""Drake side of wastegan: the simulated waste world, dataset rendering and the robot sorting cell."""
