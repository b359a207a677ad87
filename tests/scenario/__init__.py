"""Tests of formcli.scenario, in a folder that mirrors the package (a package itself, so that
its test files may share a basename with another folder's)."""
