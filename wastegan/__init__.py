"""wastegan: data-scarce robotic waste sorting.

WasteGAN data augmentation (paired image + mask generation), segmenters trained on the
augmented data, grasp-point selection, and the command line that ties them together.
The Drake robot cell lives in the sibling package ``drake_systems``.
"""

__version__ = "0.1.0"
