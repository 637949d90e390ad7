"""The traffic bridge: vehicles whose agent is gone, seen from their GCS links, published on the bus
(docs/zenoh.md "Traffic")."""
