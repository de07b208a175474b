"""Every link of README.md and docs/*.md resolves, and every module they name exists.

A link to a file must name an existing file or directory; a ``#anchor`` must be a heading of
the target, spelled as GitHub spells heading anchors. A dotted name in backticks that starts
with one of the packages (``truss_recording.reader``) must be an importable module or a
name in one, so a module that moves or is renamed cannot leave the documents behind; or one
of NOT_MODULES, dotted names that are not Python names (the entry-point group of the
control-law plugins, which must be the registry's).
"""

import importlib
import importlib.util
import os
import re

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGES = sorted(p for p in os.listdir(os.path.join(ROOT, 'src'))
                  if os.path.isfile(os.path.join(ROOT, 'src', p, 'package.xml')))

NOT_MODULES = ('fuzzy_fl_controller.control_laws',)     # registry.ENTRY_POINT_GROUP
FENCE = re.compile(r'^(```|~~~).*?^\1', re.S | re.M)
CODE_SPAN = re.compile(r'`[^`\n]*`')
LINK = re.compile(r'!?\[(?:[^\]\n]|\n(?!\n))*\]\(([^)\s]+)\)')
HEADING = re.compile(r'^#{1,6}\s+(.*?)\s*#*\s*$', re.M)


def documents():
    """List README.md and every Markdown file under docs/, relative to the root."""
    docs = sorted(os.path.join('docs', f) for f in os.listdir(os.path.join(ROOT, 'docs'))
                  if f.endswith('.md'))
    return ['README.md'] + docs


def _prose(text: str) -> str:
    """Drop fenced code blocks and code spans from ``text`` (links there are not links)."""
    return CODE_SPAN.sub('', FENCE.sub('', text))


def slug(heading: str) -> str:
    """Spell a heading's anchor as GitHub does: lower case, no punctuation, '-' for spaces."""
    text = re.sub(r'\[([^\]]*)\]\([^)]*\)', r'\1', heading)      # a link's text only
    text = re.sub(r'[^\w\- ]', '', text.strip().lower())
    return text.replace(' ', '-')


def anchors(path: str) -> set:
    """Collect the heading anchors of the Markdown file ``path`` (repeats get -1, -2, ...)."""
    with open(path, encoding='utf-8') as f:
        text = FENCE.sub('', f.read())
    seen, result = {}, set()
    for heading in HEADING.findall(text):
        base = slug(heading)
        n = seen.get(base, 0)
        seen[base] = n + 1
        result.add(base if n == 0 else f'{base}-{n}')
    return result


def broken_links(path: str) -> list:
    """List the links of the Markdown file ``path`` that do not resolve, with the reason."""
    with open(path, encoding='utf-8') as f:
        text = _prose(f.read())
    problems = []
    for target in LINK.findall(text):
        if re.match(r'^[a-z][a-z0-9+.-]*:', target):      # http:, https:, mailto:
            continue
        file_part, _, anchor = target.partition('#')
        linked = (os.path.normpath(os.path.join(os.path.dirname(path), file_part))
                  if file_part else path)
        if not os.path.exists(linked):
            problems.append(f'{target}: no file {os.path.relpath(linked, ROOT)}')
        elif anchor and (not linked.endswith('.md') or anchor not in anchors(linked)):
            problems.append(f'{target}: no heading #{anchor} in {os.path.relpath(linked, ROOT)}')
    return problems


def module_names(path: str) -> list:
    """List the dotted names in code spans that start with one of the packages."""
    with open(path, encoding='utf-8') as f:
        text = FENCE.sub('', f.read())
    pattern = re.compile(r'`((?:' + '|'.join(PACKAGES) + r')(?:\.\w+)+)(?:\(\))?`')
    return sorted(set(pattern.findall(text)))


def resolves(dotted: str) -> bool:
    """Tell whether ``dotted`` is a module, or a module followed by names defined in it."""
    parts = dotted.split('.')
    for k in range(len(parts), 0, -1):
        module = '.'.join(parts[:k])
        try:
            found = importlib.util.find_spec(module) is not None
        except ModuleNotFoundError:
            found = False
        if found:
            obj = importlib.import_module(module)
            for name in parts[k:]:
                if not hasattr(obj, name):
                    return False
                obj = getattr(obj, name)
            return True
    return False


@pytest.mark.parametrize('document', documents())
def test_every_link_resolves(document):
    assert broken_links(os.path.join(ROOT, document)) == []


@pytest.mark.parametrize('document', documents())
def test_every_module_named_exists(document):
    missing = [name for name in module_names(os.path.join(ROOT, document))
               if not resolves(name) and name not in NOT_MODULES]
    assert missing == []


def test_the_names_that_are_not_modules_are_what_the_code_calls_them():
    from fuzzy_fl_controller.core.laws import registry
    assert NOT_MODULES == (registry.ENTRY_POINT_GROUP,)
    assert not any(resolves(name) for name in NOT_MODULES)


def test_the_checks_find_a_broken_file_a_broken_anchor_and_a_moved_module(tmp_path):
    (tmp_path / 'other.md').write_text('# A title: `with_code` (and more)\n\n## Again\n'
                                       '## Again\n', encoding='utf-8')
    doc = tmp_path / 'doc.md'
    doc.write_text('[ok](other.md#a-title-with_code-and-more) [ok](other.md#again-1) '
                   '[ok](#here)\n[file](missing.md) [anchor](other.md#nowhere)\n'
                   '`[not a link](missing.md)`\n```\n[not a link](gone.md)\n```\n'
                   '# Here\n`truss_runtime.param_files.read_yaml` '
                   '`truss_runtime.no_such_module` `truss_runtime.params.no_such_name`\n',
                   encoding='utf-8')
    assert broken_links(str(doc)) == [
        'missing.md: no file ' + os.path.relpath(str(tmp_path / 'missing.md'), ROOT),
        'other.md#nowhere: no heading #nowhere in '
        + os.path.relpath(str(tmp_path / 'other.md'), ROOT)]
    assert [name for name in module_names(str(doc)) if not resolves(name)] == [
        'truss_runtime.no_such_module', 'truss_runtime.params.no_such_name']
