"""MJCF assets (runway.xml, techpod.xml, runway.png), shipped as package data."""
