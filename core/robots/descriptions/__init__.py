"""Robot descriptions authored by this project (package data)."""
