"""RGB-D perception: sources, colour segmentation, obstacle boxes in the world frame."""
