"""Tests of formcli.terminal, in a folder that mirrors the package (a package itself, so that
its test files may share a basename with another folder's)."""
