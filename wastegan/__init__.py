"""wastegan: data-scarce robotic waste sorting, the ML layer.

WasteGAN data augmentation (paired image + mask generation), segmenters trained on the augmented
data and grasp-point selection. Nothing here depends on the robot simulation: the simulated cell is a
separate package built on this one, and the ``wastegan`` command line (package ``wastegan_cli``) sits
above both.
"""

__version__ = "0.1.0"
