"""The wire: key table, msgpack codec, schemas, settings and the service runtime over Zenoh."""
