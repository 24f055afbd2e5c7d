# The built-in procedural corpus on the canonical skeleton (no files; the default data).
