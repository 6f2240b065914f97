"""The language layers: the user's words to decisions, the robot's state to words in a frame.

Takes user text and belief snapshots (``types.Snapshot``); gives decisions
(``types.Decision``) and utterances in the active frame. ``interfaces`` declares
what each part provides (engine, interpreter, narrator, backend); ``rules`` needs
no model; ``llm`` drives a local or served model; ``backends`` chooses between
them; ``notices`` carries what went wrong to the session; ``audit`` checks every
line against its frame and its snapshot.
"""
