"""Adapters to devices (cameras, projector window, trigger), each behind a typing.Protocol."""
