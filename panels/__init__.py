"""The browser workbench: one viser panel per module."""
