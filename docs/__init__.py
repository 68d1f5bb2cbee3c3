"""The physics and flight notes, shipped as package data (`tri_ftc_docs`) so every report can link them."""
