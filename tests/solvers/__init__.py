"""Tests of formcli.solvers (the top-level solvers/ folder), in a folder that mirrors it (a
package itself, so that its test files may share a basename with another folder's)."""
