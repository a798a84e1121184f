"""GLIDE (thesis ch. 3): grounding plan symbols to locations and appearances from eye tracking."""

__all__: list[str] = []
