"""The wire: MAVLink dialect, Zenoh key space, codecs, signing, link model."""
