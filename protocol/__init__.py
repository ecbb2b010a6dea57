"""The wire: MAVLink dialect, Zenoh key space, codecs, signing (docs/PROTOCOL.md).

Modules (import what you need; ``protocol.keys``/``session``/``signing`` do not load the dialect):
``constants`` ids and limits, ``errors`` ProtocolError, ``dialect`` the generated pymavlink module,
``codec`` Encoder/Decoder, ``observation_codec`` EMBER_OBSERVATION/EMBER_ACTION, ``messages`` the other
messages, ``payloads`` binary payloads, ``keys`` Zenoh key expressions, ``session`` Zenoh config,
``signing`` MAVLink 2 signing, ``bench`` the protocol benchmark.
"""
