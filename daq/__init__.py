"""Acquisition: device codecs and drivers, body model, sync, processing, recording, daemon."""
