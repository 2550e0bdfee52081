"""The simulator behind a small interface: CarRacing, its cameras, the oracle, drives, collection."""
