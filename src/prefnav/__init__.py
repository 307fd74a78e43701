"""prefnav: reward functions from human preferences (MI queries, NUTS belief) and RL driving on them."""

__version__ = "0.1.0"
