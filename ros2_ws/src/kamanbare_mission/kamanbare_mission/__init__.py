"""Mission Control, Communication and Environmental Inspection of the Kamanbare robot."""
