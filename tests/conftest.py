import os

# rgb_array rendering is offscreen already; SDL_VIDEODRIVER=dummy would make it black
os.environ.setdefault("MPLBACKEND", "Agg")
