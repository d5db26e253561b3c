"""The operator's view: the overlay recorder (one MP4 frame per control tick) and the live browser page."""
