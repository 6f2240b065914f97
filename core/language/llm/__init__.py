"""The model layers: a language model as command interpreter and narrator, constrained and guarded.

``command`` (LLMInterpreter) and ``narrator`` (LLMNarrator) over an engine;
``prompts`` the prompt files and turns they send, ``guard`` what a line must pass.
Engines: ``engine`` (LocalEngine: llama.cpp in process, on the worker of ``jobs``,
with prompt states in ``kv_states`` and on disk in ``prompt_store``, options
chosen by ``options``) and ``server`` (ServerEngine: an OpenAI-compatible server).
``generation`` holds what a call gives back, ``model_file`` the GGUF files.
"""
