"""The fuzzy feedback-linearisation controller: its numerical core and the controller node."""
