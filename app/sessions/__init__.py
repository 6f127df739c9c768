"""Sessions that last: presets (the gain set an operator found), MCAP recordings of what the loop
did and who changed what, replay and export of them."""
