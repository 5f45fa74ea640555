#!/usr/bin/env python3
"""Sizes in daemon/ (the structure issue: "no function in daemon/ over about 80 lines, no source
file over about 600 lines"): every daemon/**/*.h and *.cpp over FILE_LIMIT lines, and every
function body over FUNCTION_LIMIT lines.

A function's length is the lines from its opening brace to its closing brace, both included
(a one-line signature and its body are then the whole definition; the lines of a long parameter
list do not count against the body). Functions are found by a brace-matching heuristic, not by a
C++ parser: comments, string and character literals (raw strings too) and preprocessor lines are
blanked first, then each `{` at namespace or class scope is classified from the text before it
(namespace, class/struct/union, enum or initializer, or a function definition: a parameter list
with its qualifiers, trailing return type or constructor initializer list). Everything inside a
function body, its lambdas and local classes too, counts as part of that function. Lambdas
assigned at namespace or class scope count as functions named after their variable.

Usage: scripts/check_daemon_sizes.py [ROOT]    (ROOT: the repository, default: this script's)
Exit 0 when nothing is over, 1 listing the offenders as
  path:line: function NAME is N lines (limit 80)
  path:1: file is N lines (limit 600)
Offences named in ALLOWED are printed as notes and do not fail; an entry that no longer matches
is printed too, so that it can be removed.
"""
import bisect
import os
import re
import sys

FUNCTION_LIMIT = 80
FILE_LIMIT = 600

# Known offences, allowed for now (only in daemon/run/ and daemon/session/). None today: the
# run controller and capture were rewritten (the run state machine, the bench session).
ALLOWED = {}
ALLOWED_ROOMS = ("daemon/run/", "daemon/session/")

IDENT = re.compile(r"[A-Za-z_]\w*")
# An access specifier before a member ("public:"), not part of its declaration.
ACCESS = re.compile(r"^\s*(?:(?:public|protected|private)\s*:(?!:)\s*)+")
# A qualifier's template arguments, nested two deep at most (Outer<std::pair<A, B>>::).
TEMPLATE_ARGS = r"(?:<[^;{}()<>]*(?:<[^;{}()<>]*>[^;{}()<>]*)*>)"


def blank(text):
    """text with comments, preprocessor lines and the contents of literals replaced by spaces
    (newlines and the literals' quotes kept: `extern "C"` stays recognisable, `'{'` and "}"
    count no brace)."""
    out = []
    i, n = 0, len(text)
    line_start = True
    while i < n:
        c = text[i]
        if line_start and c in " \t":
            out.append(c)
            i += 1
            continue
        if line_start and c == "#":  # a preprocessor line, with its continuations
            while i < n and text[i] != "\n":
                if text[i] == "\\" and i + 1 < n and text[i + 1] == "\n":
                    out.append(" \n")
                    i += 2
                    continue
                out.append(" ")
                i += 1
            continue
        line_start = False
        if c == "\n":
            out.append(c)
            line_start = True
            i += 1
        elif text.startswith("//", i):
            while i < n and text[i] != "\n":
                out.append(" ")
                i += 1
        elif text.startswith("/*", i):
            end = text.find("*/", i + 2)
            end = n if end < 0 else end + 2
            out.append(re.sub(r"[^\n]", " ", text[i:end]))
            i = end
        elif c == '"' or c == "'":
            m = re.search(r"(?:u8|u|U|L)?R$", text[max(0, i - 3):i])
            if c == '"' and m and not re.match(r"\w", text[i - len(m.group(0)) - 1:i - len(m.group(0))] or " "):
                # A raw string: R"delim( ... )delim".
                paren = text.find("(", i)
                delim = text[i + 1:paren]
                end = text.find(")" + delim + '"', paren)
                end = n if end < 0 else end + len(delim) + 2
            elif c == "'" and i > 0 and re.match(r"[0-9A-Fa-f]", text[i - 1]) and \
                    i + 1 < n and re.match(r"[0-9A-Fa-f]", text[i + 1]) and \
                    re.search(r"\b\d[\w']*$", text[max(0, i - 40):i]):
                out.append(" ")  # a digit separator: 1'000'000
                i += 1
                continue
            else:
                end = i + 1
                while end < n and text[end] != c and text[end] != "\n":
                    end += 2 if text[end] == "\\" else 1
                end = min(end + 1, n)
            body = text[i + 1:end - 1]
            out.append(c + re.sub(r"[^\n]", " ", body) + c)
            i = end
        else:
            out.append(c)
            i += 1
    return "".join(out)


def strip_template_prefix(header):
    """header without a leading `template <...>` (nested angle brackets matched)."""
    h = header.lstrip()
    while h.startswith("template"):
        k = h.find("<")
        if k < 0:
            return h
        depth = 0
        for j in range(k, len(h)):
            if h[j] == "<":
                depth += 1
            elif h[j] == ">":
                depth -= 1
                if depth == 0:
                    h = h[j + 1:].lstrip()
                    break
        else:
            return h
    return h


def top_level(header):
    """header with everything inside (), [] and {} blanked (the brackets kept)."""
    out, depth = [], 0
    for c in header:
        if c in "([{":
            out.append(c if depth == 0 else " ")
            depth += 1
        elif c in ")]}":
            depth = max(0, depth - 1)
            out.append(c if depth == 0 else " ")
        else:
            out.append(c if depth == 0 else " ")
    return "".join(out)


def function_name(header):
    """The declarator's name in a function definition's header: the qualified identifier (or
    operator) before its parameter list; None when header is not a function definition."""
    h = strip_template_prefix(header)
    # operator()'s own parentheses are its name, not its parameter list.
    flat = top_level(re.sub(r"\boperator\s*\(\s*\)", "operator_call", h))
    # The parameter list: the first top-level (...) that follows a name, not a keyword's
    # parentheses (alignas, decltype, noexcept, ...).
    for m in re.finditer(r"\(", flat):
        before = flat[:m.start()].rstrip()
        name = re.search(r"((?:[A-Za-z_]\w*\s*" + TEMPLATE_ARGS + r"?\s*::\s*)*~?\s*"
                         r"(?:operator\s*(?:\(\s*\)|[^\s(]+|\s+[\w:<>*&\s]+?)|[A-Za-z_]\w*))$",
                         before)
        if not name:
            continue
        word = name.group(1).split("::")[-1].strip()
        if word in ("decltype", "alignas", "noexcept", "requires", "sizeof", "static_assert",
                    "if", "for", "while", "switch", "return"):
            continue
        # After the parameter list: qualifiers, a trailing return type, or a constructor's
        # initializer list; anything else (an initializer, a second declarator) is no function.
        rest = flat[m.start():]
        close = rest.find(")")
        if close < 0:
            return None
        rest = rest[close + 1:].strip()
        if re.match(r"^(?:\s*(?:const|volatile|noexcept|override|final|mutable|&&|&|throw|"
                    r"constexpr|consteval|try|\(\s*\)))*\s*(?:->.*|requires.*|:[^:].*|:)?$",
                    rest, re.S):
            if "operator" in name.group(1):
                return re.sub(r"\s+", " ", name.group(1)).strip().replace("operator_call",
                                                                          "operator()")
            # Template arguments of a qualifier left out: TwinStream<Sample, Base>::run is
            # TwinStream::run.
            qualified = re.sub(r"\s+", "", name.group(1))
            while re.search(r"<[^<>]*>", qualified):
                qualified = re.sub(r"<[^<>]*>", "", qualified)
            return qualified
        return None
    return None


def scope_kind(header):
    """What a `{` at namespace or class scope opens, from the text since the previous `;`, `{`
    or `}` of that scope: ("namespace"|"class"|"function"|"other", name)."""
    h = strip_template_prefix(re.sub(ACCESS, "", header))
    flat = top_level(h)
    if re.search(r"\bnamespace\b", flat) or re.match(r'^\s*extern\s*"\s*"\s*$', flat):
        return "namespace", None
    if re.match(r"^\s*(?:typedef\s+)?(?:class|struct|union)\b", flat):
        # The name after the keyword and its attributes ([[...]], alignas(...)); "" when none.
        m = re.match(r"^\s*(?:typedef\s+)?(?:class|struct|union)\s*"
                     r"(?:(?:\[\s*\]|alignas\s*\(\s*\))\s*)*([A-Za-z_]\w*)?", flat)
        name = m.group(1) if m and m.group(1) not in (None, "final") else ""
        return "class", name
    if re.match(r"^\s*enum\b", flat):
        return "other", None
    eq = re.search(r"(?<![=!<>+\-*/%&|^])=(?!=)", flat)
    if eq and "operator" not in flat[:eq.start()]:
        after = h[eq.end():].lstrip()
        if after.startswith("["):  # a lambda at namespace or class scope
            var = IDENT.findall(flat[:eq.start()])
            return "function", var[-1] if var else "lambda"
        return "other", None
    name = function_name(h)
    if name:
        return "function", name
    return "other", None


def match_brace(code, i):
    """Index of the `}` matching the `{` at i (len(code) when unmatched)."""
    depth = 0
    for j in range(i, len(code)):
        if code[j] == "{":
            depth += 1
        elif code[j] == "}":
            depth -= 1
            if depth == 0:
                return j
    return len(code)


def ctor_init_brace(header):
    """True when a `{` after header is a member's brace initializer inside a constructor's
    initializer list (`Foo::Foo(int x) : a_{x}`), not the constructor's body."""
    flat = top_level(strip_template_prefix(header))
    m = re.search(r"\)\s*(?:noexcept\s*(?:\(\s*\))?\s*)?:(?!:)(.*)$", flat, re.S)
    if not m:
        return False
    tail = m.group(1).rstrip()
    return bool(re.search(r"[\w>]$", tail))


def functions(code, offset=0, class_name=None):
    """(name, header offset, "{" offset, "}" offset) of each function defined in code (offsets
    from offset): at namespace scope and in classes, recursively; a member's name is qualified
    with its class'."""
    found = []
    header_start = 0
    parens = 0  # open ( in the current header: a { inside them is an argument, not a scope
    i = 0
    n = len(code)
    while i < n:
        c = code[i]
        if c == "(":
            parens += 1
        elif c == ")":
            parens = max(0, parens - 1)
        elif c in ";}" and parens == 0:
            header_start = i + 1
        elif c == "{":
            header = code[header_start:i]
            if parens > 0 or ctor_init_brace(header):
                # A braced argument (a default argument `= {}`, `Options{...}` in a base
                # initializer) or a member's brace initializer: part of the header.
                i = match_brace(code, i) + 1
                continue
            kind, name = scope_kind(header)
            end = match_brace(code, i)
            if kind == "namespace":
                found += functions(code[i + 1:end], offset + i + 1, class_name)
            elif kind == "class":
                found += functions(code[i + 1:end], offset + i + 1, name)
            elif kind == "function":
                if class_name and "::" not in name:
                    name = class_name + "::" + name
                lead = re.search(r"\S", header)
                name_at = header_start + (lead.start() if lead else 0)
                found.append((name, offset + name_at, offset + i, offset + end))
            header_start = end + 1
            parens = 0
            i = end + 1
            continue
        i += 1
    return found


def line_starts(code):
    """The offset of each line's first character in code."""
    return [0] + [m.end() for m in re.finditer(r"\n", code)]


def line_of(starts, pos):
    """The 1-based line of offset pos, from line_starts()."""
    return bisect.bisect_right(starts, pos)


def check_file(root, rel):
    with open(os.path.join(root, rel), encoding="utf-8", errors="replace") as f:
        text = f.read()
    offences = []  # (line, key, message)
    lines = text.count("\n") + (0 if text.endswith("\n") or not text else 1)
    if lines > FILE_LIMIT:
        offences.append((1, "<file>", f"file is {lines} lines (limit {FILE_LIMIT})"))
    code = blank(text)
    starts = line_starts(code)
    for name, name_at, open_at, close_at in functions(code):
        # Reported at the line of the parameter list's "(", not of a template<> line before it.
        header = code[name_at:open_at]
        paren = header.find("(")
        first = line_of(starts, name_at + (paren if paren >= 0 else 0))
        body = line_of(starts, close_at) - line_of(starts, open_at) + 1
        if body > FUNCTION_LIMIT:
            offences.append((first, name,
                             f"function {name} is {body} lines (limit {FUNCTION_LIMIT})"))
    return offences


def main():
    root = os.path.abspath(sys.argv[1] if len(sys.argv) > 1 else
                           os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    for path in ALLOWED:
        if not path.startswith(ALLOWED_ROOMS):
            print(f"check_daemon_sizes.py: ALLOWED may only name files of "
                  f"{' and '.join(ALLOWED_ROOMS)}, not {path}", file=sys.stderr)
            return 2
    daemon = os.path.join(root, "daemon")
    if not os.path.isdir(daemon):
        print(f"check_daemon_sizes.py: no daemon/ in {root}", file=sys.stderr)
        return 2
    files = []
    for dirpath, dirnames, filenames in os.walk(daemon):
        dirnames.sort()
        for fn in sorted(filenames):
            if fn.endswith((".h", ".cpp")):
                files.append(os.path.relpath(os.path.join(dirpath, fn), root))
    failures, notes, used = [], [], set()
    for rel in files:
        rel_posix = rel.replace(os.sep, "/")
        allowed = ALLOWED.get(rel_posix, set())
        for line, key, message in check_file(root, rel):
            text = f"{rel_posix}:{line}: {message}"
            if key in allowed:
                used.add((rel_posix, key))
                notes.append(text + " (allowed for now: ALLOWED in scripts/check_daemon_sizes.py)")
            else:
                failures.append(text)
    for path, keys in sorted(ALLOWED.items()):
        for key in sorted(keys):
            if (path, key) not in used:
                notes.append(f"{path}: ALLOWED entry {key!r} is no longer over the limits; "
                             f"remove it from scripts/check_daemon_sizes.py")
    for note in notes:
        print("note: " + note)
    for failure in failures:
        print(failure)
    if failures:
        print(f"{len(failures)} over the limits ({FUNCTION_LIMIT} lines per function, "
              f"{FILE_LIMIT} per file) in daemon/")
        return 1
    print(f"daemon/: {len(files)} files, none over {FILE_LIMIT} lines, "
          f"no function over {FUNCTION_LIMIT} lines")
    return 0


if __name__ == "__main__":
    sys.exit(main())
