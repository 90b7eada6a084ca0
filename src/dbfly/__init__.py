"""dbfly: experiment platform for DBFly-style VLN UAV navigation."""
__version__ = "0.1.0"
