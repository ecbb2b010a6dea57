"""The wire: MAVLink dialect, Zenoh key space, codecs, signing (docs/PROTOCOL.md).

Modules (import what you need; ``protocol.keys``/``session``/``signing`` do not load the dialect):
``constants`` ids and limits, ``errors`` ProtocolError, ``dialect`` the generated pymavlink module,
``specs`` one spec per project message (its sender, key, checks and Observations/Actions fields, from which
the checks, builders, packers and the docs' tables are derived), ``codec`` Encoder/Decoder,
``observation_codec`` EMBER_OBSERVATION/EMBER_ACTION, ``messages`` the builders (``frame``) and the other
messages, ``payloads`` binary payloads, ``keys`` Zenoh key expressions, ``session`` Zenoh config,
``signing`` MAVLink 2 signing, ``runtime`` the one Zenoh runtime of every process.
"""
