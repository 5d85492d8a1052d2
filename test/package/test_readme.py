"""README stays a front page a newcomer can run: under MAX_README_LINES lines; every command of
its bash blocks names scripts, executables, verbs, options, parameters, topics and files that
exist (each verb's own parser takes the exact command line, and ``--help`` works for each verb
and executable used); every link of README and docs/index.md resolves, docs/index.md lists every
document, and the docs' links to README sections find them."""

from __future__ import annotations

import ast
import contextlib
import inspect
import io
import re
import shlex
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

MAX_README_LINES = 250
INDEX = 'docs/index.md'
SHELL_LANGUAGES = {'bash', 'sh', 'shell', 'console'}
FENCE = re.compile(r'^```(?P<lang>[\w-]*)\n(?P<body>.*?)^```', re.MULTILINE | re.DOTALL)
LINK = re.compile(r'\[[^\]]*\]\((?P<target>[^)\s]+)\)')
DOC_MENTION = re.compile(r'(?<![\w/.])docs/[\w./-]+\.md')
PACKAGE_PREFIX = '$(ros2 pkg prefix injector_sim)'
"""The one command substitution README may use: the installed package, i.e. the source tree."""
SHARE = '@prefix@/share/injector_sim/'
EXTERNAL_TOOLS = {'rosdep', 'colcon'}
"""Commands of a ROS 2 install that README runs as their own docs say (not ours to check)."""
LIFECYCLE_TRANSITIONS = {'configure', 'activate', 'deactivate', 'cleanup', 'shutdown'}
ROS_PARAM_VERBS = {'set', 'get', 'describe'}
HELP_ALIASES = {'--help': '-h'}
"""argparse's usage line names -h only."""


def code_blocks(text: str, languages: set[str]) -> list[str]:
    return [m['body'] for m in FENCE.finditer(text) if m['lang'] in languages]


def shell_lines(block: str, console: bool = False) -> Iterator[str]:
    """The logical command lines of a shell block: continuations joined, heredoc bodies and
    (console) output lines skipped."""
    heredoc_end = None
    pending = ''
    for raw in block.splitlines():
        if heredoc_end is not None:
            heredoc_end = None if raw.strip() == heredoc_end else heredoc_end
            continue
        line = raw
        if console and not pending:
            if not line.startswith('$ '):
                continue
            line = line[2:]
        if line.rstrip().endswith('\\'):
            pending += line.rstrip()[:-1] + ' '
            continue
        line, pending = pending + line, ''
        marker = re.search(r"<<-?\s*'?(\w+)'?", line)
        if marker:
            heredoc_end = marker[1]
        if line.strip():
            yield line


def commands(line: str) -> list[list[str]]:
    """Split one command line into simple commands (at ``;``, ``&&``, ``||``, ``|``)."""
    lexer = shlex.shlex(line.replace(PACKAGE_PREFIX, '@prefix@'), posix=True,
                        punctuation_chars=';&|')
    lexer.whitespace_split = True
    lexer.commenters = '#'
    result: list[list[str]] = [[]]
    for token in lexer:
        if token in {';', '&&', '||', '|', '&'}:
            result.append([])
        else:
            result[-1].append(token)
    return [c for c in result if c]


def github_slug(heading: str) -> str:
    text = re.sub(r'[^\w\- ]', '', heading.strip().lower())
    return text.replace(' ', '-')


def anchors(path: Path) -> set[str]:
    """The anchors GitHub gives the headings of a Markdown file (outside code blocks)."""
    text = FENCE.sub('', path.read_text())
    seen: dict[str, int] = {}
    result = set()
    for match in re.finditer(r'^#{1,6} +(.+?) *#*$', text, re.MULTILINE):
        slug = github_slug(match[1])
        count = seen.get(slug, 0)
        seen[slug] = count + 1
        result.add(slug if count == 0 else f'{slug}-{count}')
    return result


class CommandChecker:
    """Checks README's commands against the source tree; collects what does not exist."""

    def __init__(self, root: Path):
        self.root = root
        self.errors: list[str] = []
        self.verbs_used: set[str] = set()
        self.executables_used: set[str] = set()
        self.executables = console_scripts(root)
        self.sources = '\n'.join(p.read_text() for pattern in ('scripts/*', 'injector_sim/**/*.py')
                                 for p in root.glob(pattern) if p.is_file())

    def error(self, command: list[str], message: str) -> None:
        self.errors.append(f'`{shlex.join(command)}`: {message}')

    def check(self, command: list[str]) -> None:
        while command and re.fullmatch(r'\w+=.*', command[0]):
            self.check_variable(command, command[0])
            command = command[1:]
        if not command:
            return
        head, args = command[0], command[1:]
        if head == 'export':
            for assignment in args:
                self.check_variable(command, assignment)
        elif head in {'source', '.'}:
            if not args or not (args[0].startswith('install/') or self.exists(args[0])):
                self.error(command, 'sources a file that does not exist')
        elif head == 'bash':
            self.check_script(command, args)
        elif head in {'python', 'python3', '.venv/bin/python'}:
            self.check_python(command, args)
        elif head == 'ros2':
            self.check_ros2(command, args)
        elif head not in EXTERNAL_TOOLS:
            self.error(command, f'{head!r} is a command this test cannot check: teach it')

    def exists(self, path: str) -> bool:
        return (self.root / path.replace(SHARE, '')).exists()

    def check_variable(self, command: list[str], assignment: str) -> None:
        name = assignment.partition('=')[0]
        if not re.search(rf'(?<!\w){re.escape(name)}(?!\w)', self.sources):
            self.error(command, f'sets {name}, which no script or module reads')

    def check_script(self, command: list[str], args: list[str]) -> None:
        if not args or not self.exists(args[0]):
            self.error(command, 'runs a script that does not exist')
            return
        script, rest = args[0], args[1:]
        if script == 'scripts/run.sh':
            if not rest:
                self.error(command, 'names no executable')
            else:
                self.check_executable(command, rest[0], rest[1:])
        elif script == 'scripts/bringup.sh':  # exec python -m injector_sim bringup "$@"
            self.check_verb(command, ['bringup', *rest])

    def check_python(self, command: list[str], args: list[str]) -> None:
        if args[:2] == ['-m', 'injector_sim']:
            self.check_verb(command, args[2:])
        elif args[:2] == ['-m', 'pytest']:
            return
        elif not args or args[0].startswith('-') or not self.exists(args[0]):
            self.error(command, 'runs a Python file or module this test does not know')

    def check_verb(self, command: list[str], argv: list[str]) -> None:
        from injector_sim.__main__ import VERBS, build_parser

        if not argv or argv[0] not in VERBS:
            self.error(command, f'no such verb (verbs: {", ".join(VERBS)})')
            return
        self.verbs_used.add(argv[0])
        stderr = io.StringIO()
        try:
            with contextlib.redirect_stderr(stderr), contextlib.redirect_stdout(io.StringIO()):
                build_parser().parse_args(argv)
        except SystemExit as stop:
            if stop.code:
                self.error(command, f'the verb refuses it: {stderr.getvalue().strip()}')
        self.check_paths(command, argv[1:])

    def check_paths(self, command: list[str], args: list[str]) -> None:
        """Files of the source tree that a command reads exist (``out/`` is generated)."""
        for arg in args:
            if re.match(r'(config|scripts|launch|docs|test|benchmarks)/', arg) or \
                    arg.startswith(SHARE):
                if not self.exists(arg):
                    self.error(command, f'{arg} does not exist')

    def check_executable(self, command: list[str], name: str, args: list[str]) -> None:
        if name not in self.executables:
            known = ', '.join(self.executables)
            self.error(command, f'no executable {name!r} (setup.py: {known})')
            return
        self.executables_used.add(name)
        own = args[:args.index('--ros-args')] if '--ros-args' in args else args
        ros = args[len(own) + 1:]
        if name == 'node':
            usage = executable_help(self.root, 'node')
            unknown = [a for a in own if not re.search(
                rf'(?<![\w-]){re.escape(HELP_ALIASES.get(a, a))}(?![\w-])', usage)]
            if unknown:
                self.error(command, f'node --help does not list {unknown}')
        elif name == 'record':
            from injector_sim.ros.recorder import build_parser

            stderr = io.StringIO()
            try:
                with contextlib.redirect_stderr(stderr):
                    build_parser().parse_args(own)
            except SystemExit as stop:
                if stop.code:
                    self.error(command, f'record refuses it: {stderr.getvalue().strip()}')
        elif own:
            self.error(command, f'{name} takes no options of its own')
        self.check_ros_args(command, name, ros)
        self.check_paths(command, own)

    def has_parameter(self, executable: str, name: str) -> bool:
        if executable == 'ecu_demo':
            from injector_sim.ros.ecu_node import SETTINGS

            return name in SETTINGS
        if executable == 'node':  # --help lists every setting and model parameter
            usage = executable_help(self.root, 'node')
            return re.search(rf'(?<!\w){re.escape(name)}(?!\w)', usage) is not None
        return False

    def check_ros_args(self, command: list[str], executable: str, args: list[str]) -> None:
        it = iter(args)
        for flag in it:
            value = next(it, None)
            if value is None:
                self.error(command, f'{flag} without a value')
            elif flag in {'-p', '--param'}:
                name = value.partition(':=')[0]
                if not self.has_parameter(executable, name):
                    self.error(command, f'{executable} has no parameter {name!r}')
            elif flag == '--params-file':
                if not value.startswith('out/') and not self.exists(value):
                    self.error(command, f'params file {value} does not exist')
            elif flag not in {'-r', '--remap', '--log-level'}:
                self.error(command, f'ROS argument {flag} is not one this test knows')

    def check_ros2(self, command: list[str], args: list[str]) -> None:
        from injector_sim import interface

        verb = args[:2]
        if verb == ['run', 'injector_sim']:
            if len(args) < 3:
                self.error(command, 'names no executable')
            else:
                self.check_executable(command, args[2], args[3:])
        elif verb == ['launch', 'injector_sim']:
            self.check_launch(command, args[2:])
        elif verb == ['topic', 'pub']:
            positional = [a for a in args[2:] if not a.startswith('-')]
            inputs = {**interface.INPUT_TOPICS, **interface.NODE_INPUT_TOPICS}
            topic, msg_type = (positional + ['', ''])[:2]
            if inputs.get(topic.rsplit('/', 1)[-1]) != msg_type:
                self.error(command, f'no input topic {topic} of type {msg_type} '
                                    f'(inputs: {inputs})')
        elif verb == ['service', 'call']:
            if args[2:3] and not args[2].endswith('/' + interface.RESET_SERVICE) or \
                    args[3:4] != ['std_srvs/srv/Trigger']:
                self.error(command, f'the node serves ~/{interface.RESET_SERVICE} '
                                    '(std_srvs/srv/Trigger) only')
        elif args[:1] == ['param'] and args[1:2] and args[1] in ROS_PARAM_VERBS:
            name = args[3] if len(args) > 3 else ''
            if not name or not self.has_parameter('node', name):
                self.error(command, f'the node has no parameter {name!r}')
        elif verb == ['lifecycle', 'set']:
            if args[3:4] and args[3] not in LIFECYCLE_TRANSITIONS:
                self.error(command, f'no lifecycle transition {args[3]!r}')
        else:
            self.error(command, 'a ros2 command this test cannot check: teach it')

    def check_launch(self, command: list[str], args: list[str]) -> None:
        if not args or not (self.root / 'launch' / args[0]).is_file():
            self.error(command, 'no such launch file in launch/')
            return
        source = (self.root / 'launch' / args[0]).read_text()
        declared = set(re.findall(r"DeclareLaunchArgument\(\s*'(\w+)'", source))
        for arg in args[1:]:
            name, sep, _ = arg.partition(':=')
            if not sep or name not in declared:
                self.error(command, f'{args[0]} declares no argument {name!r} ({declared})')


_HELP: dict[str, str] = {}


def console_scripts(root: Path) -> dict[str, str]:
    """The package's executables (setup.py's console scripts): name -> module:function."""
    return dict(re.findall(r"'(\w+) = ([\w.]+:\w+)'", (root / 'setup.py').read_text()))


def executable_help(root: Path, name: str) -> str:
    """What the executable's console-script entry point prints for ``--help``."""
    if name not in _HELP:
        module, function = console_scripts(root)[name].split(':')
        code = (f'import sys; from {module} import {function}; '
                f'sys.exit({function}(["--help"]))')
        proc = subprocess.run([sys.executable, '-c', code], cwd=root, capture_output=True,
                              text=True, timeout=600, check=False)
        assert proc.returncode == 0, f'{name} --help failed:\n{proc.stdout}{proc.stderr}'
        _HELP[name] = proc.stdout
    return _HELP[name]


@pytest.fixture(scope='module')
def readme(repo_root) -> str:
    return (repo_root / 'README.md').read_text()


@pytest.fixture(scope='module')
def checked(repo_root, readme) -> CommandChecker:
    checker = CommandChecker(repo_root)
    for lang in SHELL_LANGUAGES:
        for block in code_blocks(readme, {lang}):
            for line in shell_lines(block, console=lang == 'console'):
                for command in commands(line):
                    checker.check(command)
    return checker


def test_readme_is_short(readme):
    lines = readme.count('\n')
    assert lines < MAX_README_LINES, (
        f'README.md has {lines} lines (under {MAX_README_LINES}): move details into docs/')


def test_readme_keeps_the_quick_start(readme):
    blocks = [b.split() for b in code_blocks(readme, SHELL_LANGUAGES)]
    assert ['bash', 'scripts/demo.sh', 'bash', 'scripts/test.sh'] in blocks


def test_readme_commands_name_what_exists(checked):
    assert checked.verbs_used and checked.executables_used  # the parser found the commands
    assert not checked.errors, 'README commands that would not run:\n' + '\n'.join(checked.errors)


def test_verbs_and_executables_readme_uses_answer_help(repo_root, checked):
    from injector_sim.__main__ import main

    first = sorted(checked.verbs_used)[0]  # the real entry point, from a fresh process
    proc = subprocess.run([sys.executable, '-m', 'injector_sim', first, '--help'],
                          cwd=repo_root, capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == 0 and 'usage:' in proc.stdout, f'{first} --help: {proc.stderr}'
    for verb in sorted(checked.verbs_used):
        out = io.StringIO()
        with contextlib.redirect_stdout(out), pytest.raises(SystemExit) as stop:
            main([verb, '--help'])
        assert stop.value.code in (0, None) and 'usage:' in out.getvalue(), verb
    for name in sorted(checked.executables_used & {'node'}):
        assert 'usage:' in executable_help(repo_root, name)


def test_readme_python_uses_the_plugin_as_it_is(readme):
    from injector_sim import testing
    from injector_sim.ros.testing import VirtualInjectors

    handle_source = inspect.getsource(VirtualInjectors)
    for block in code_blocks(readme, {'python'}):
        tree = ast.parse(block)
        for node in ast.walk(tree):
            if isinstance(node, ast.FunctionDef):
                for arg in node.args.args:
                    assert hasattr(testing, arg.arg), f'the plugin has no fixture {arg.arg}'
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) \
                    and node.value.id == 'inj':
                assert hasattr(VirtualInjectors, node.attr) or \
                    f'self.{node.attr} =' in handle_source, f'VirtualInjectors has no {node.attr}'


@pytest.mark.parametrize('document', ['README.md', INDEX])
def test_links_resolve(repo_root, document):
    path = repo_root / document
    text = path.read_text()
    broken = []
    for match in LINK.finditer(FENCE.sub('', text)):
        target = match['target']
        if re.match(r'[a-z]+:', target):
            continue
        file_part, _, anchor = target.partition('#')
        resolved = (path.parent / file_part).resolve() if file_part else path
        if not resolved.exists():
            broken.append(target)
        elif anchor and resolved.suffix == '.md' and anchor not in anchors(resolved):
            broken.append(target)
    for mention in DOC_MENTION.findall(text):
        if not (repo_root / mention).exists():
            broken.append(mention)
    assert not broken, f'{document}: links that do not resolve: {broken}'


def test_index_lists_every_document(repo_root):
    index = repo_root / INDEX
    linked = {(index.parent / m['target'].partition('#')[0]).resolve()
              for m in LINK.finditer(index.read_text())}
    missing = [p.name for p in sorted((repo_root / 'docs').glob('*.md'))
               if p != index and p.resolve() not in linked]
    assert not missing, f'{INDEX} does not list {missing}: add a line for each'


def test_docs_links_to_readme_sections_resolve(repo_root):
    readme = (repo_root / 'README.md').resolve()
    readme_anchors = anchors(readme)
    broken = []
    for doc in sorted((repo_root / 'docs').rglob('*.md')):
        for match in LINK.finditer(doc.read_text()):
            file_part, _, anchor = match['target'].partition('#')
            if file_part and (doc.parent / file_part).resolve() == readme \
                    and anchor and anchor not in readme_anchors:
                broken.append(f'{doc.relative_to(repo_root)}: {match["target"]}')
    assert not broken, f'links to README sections that do not exist: {broken}'
