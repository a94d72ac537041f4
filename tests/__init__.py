"""The tests of allocator."""
