"""The policy server (dbfly-serve): websockets + msgpack, dynamic batching, auth and limits."""
