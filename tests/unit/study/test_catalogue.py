"""The participant's catalogues (web/locales/<code>.toml): every language has exactly the English keys in
each table, and the fields each English text fills in ({name}) are the fields of its translation."""

from __future__ import annotations

import re

import pytest

from web.catalogue import LOCALES, REFERENCE, TABLES, CatalogueError, catalogue

LANGUAGES = sorted(p.stem for p in LOCALES.glob("*.toml"))


def test_italian_is_shipped() -> None:
    assert {"en", "it"} <= set(LANGUAGES)


@pytest.mark.parametrize("table", TABLES)
@pytest.mark.parametrize("language", LANGUAGES)
def test_each_catalogue_has_the_english_keys_and_fields(language: str, table: str) -> None:
    texts, english = catalogue(language, table), catalogue(REFERENCE, table)
    assert set(texts) == set(english)
    fields = re.compile(r"\{(\w+)\}")
    for key, text in english.items():
        assert set(fields.findall(texts[key])) == set(fields.findall(text)), (language, table, key)
        assert texts[key].strip(), (language, table, key)


def test_a_language_without_a_catalogue_is_refused_in_one_line() -> None:
    with pytest.raises(CatalogueError, match=r"no page texts for language 'xx': add web/locales/xx.toml"):
        catalogue("xx")
