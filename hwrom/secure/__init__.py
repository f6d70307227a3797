"""A society\x27s keys and what is made from them (needs `cryptography`: never imported by robots)."""
