# DDS services: each a library plus a thin main.
