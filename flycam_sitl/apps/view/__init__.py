"""The live fleet view: a local web page fed from the fleet's shared memory and the Zenoh bus (docs/view.md)."""
