"""Sessions: the simulator, navigation, the BDI loop, the language layers and a recorder, as asyncio tasks.

Takes a world, a backend, a frame policy and user input (typed or scripted);
gives session events for a UI and a recording. One builder serves the app,
scripted runs, replay, the stimulus build and the study modes.
"""
