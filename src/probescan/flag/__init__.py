"""The flag on the probe: its model, printable artwork, detection in one image, tracking."""
