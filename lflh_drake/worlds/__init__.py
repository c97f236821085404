"""BARN worlds: loader, validation, cellular-automaton generator and plots."""
