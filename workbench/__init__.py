"""Nextage Workbench: plan and control coordinated dual-arm manipulation."""
