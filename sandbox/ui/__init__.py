"""The browser sandbox (`python -m sandbox serve`): a viser page over a 500 Hz loop process."""
