"""Bring-up tools of the Kamanbare robot: the kamanbare-bag recorder and player."""
