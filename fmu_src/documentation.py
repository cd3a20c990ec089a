"""The HTML page of one FMU: ``documentation/index.html`` inside it.

FMI 2.0 reserves the FMU's ``documentation/`` folder for documentation, with
``index.html`` as its entry point (tools such as Dymola, OMEdit and FMPy's
GUI open it). :func:`render_page` writes that page from what the build
already knows: the slave's description and docstrings, the core's docstring
summary, the variable list of ``core_slave.variable_specs`` (with the unit and
start value the model description gets; the ports table and the variables
table are both written from it, so no docstring lists a port), the default
experiment, and the CPython versions the native layer accepts and the
parameter set baked in as start values.
``build_fmus.py`` passes these in; nothing here keeps its own list.

The page is plain HTML with a little inline CSS and no JavaScript; every
text is escaped. This module runs at build time only (standard library).
"""
import html
import re
import sys

PAGE = "documentation/index.html"  # inside the FMU

_STYLE = """
body { font-family: sans-serif; max-width: 72em; margin: 1em auto; padding: 0 1em; line-height: 1.4; }
table { border-collapse: collapse; margin: 0.5em 0 1em; }
th, td { border: 1px solid #bbb; padding: 0.2em 0.5em; text-align: left; vertical-align: top; }
thead th { background: #eee; }
code { background: #f4f4f4; padding: 0 0.2em; }
.lead { font-size: 1.1em; }
"""

# ``literal`` and :role:`target` in docstrings become <code>
_INLINE = re.compile(r"``(.+?)``|:[a-z]+:`~?(.+?)`")


def _inline(text):
    """Escape ``text`` for HTML; docstring literals and cross-references become ``<code>``."""
    out, end = [], 0
    for match in _INLINE.finditer(text):
        out.append(html.escape(text[end:match.start()]))
        out.append(f"<code>{html.escape(match.group(1) or match.group(2))}</code>")
        end = match.end()
    out.append(html.escape(text[end:]))
    return "".join(out)


def _paragraphs(text):
    """Paragraphs (separated by blank lines) of a docstring, each joined into one line."""
    blocks = re.split(r"\n\s*\n", (text or "").strip())
    return [" ".join(line.strip() for line in block.splitlines()) for block in blocks if block.strip()]


def _value(value):
    """A start value as text: the shortest repr that reads back to the same number."""
    return "" if value is None else repr(value)


def _start_values_paragraph(start_values):
    """What the start values of the parameters are: a baked parameter set or the core's defaults."""
    if start_values is None:
        return ["<p>The start values are the core's defaults (the table below).</p>"]
    name, digest, count = start_values
    return [f'<p id="start-values">The start values of {count} parameters come from the parameter file '
            f'<code id="parameter-file">{html.escape(name)}</code> (SHA-256 <code id="parameter-file-sha256">'
            f"{html.escape(digest)}</code>), baked in when the FMU was built "
            "(<code>servo-cosim build --params FILE</code> bakes another); the others are the core's "
            "defaults. A host that sets nothing gets this set.</p>"]


def _ports_table(variables):
    """The inputs and outputs of ``variables`` (as :func:`render_page` takes them) as an HTML table."""
    lines = ["<p>The inputs and outputs (all variables, parameters included, are listed under "
             "<a href=\"#variables\">Variables</a>):</p>",
             '<table id="ports">',
             "<thead><tr><th>port</th><th>causality</th><th>unit</th><th>description</th></tr></thead>",
             "<tbody>"]
    for spec, unit, _ in variables:
        if spec.causality in ("input", "output"):
            cells = (spec.name, spec.causality, unit, spec.description)
            lines.append("<tr>" + "".join(f"<td>{html.escape(cell)}</td>" for cell in cells) + "</tr>")
    return lines + ["</tbody>", "</table>"]


def render_page(model_name, slave_class, slave_doc, variables, supported, tested, python_variable,
                pythonfmu_version, inner_suffix, platform="linux64", start_values=None):
    """The documentation page of one FMU.

    Parameters
    ----------
    model_name : str
        Model identifier, e.g. ``"FrictionJoint"``.
    slave_class : type
        The ``core_slave.CoreSlave`` subclass (``description``,
        ``default_experiment``, ``core_class`` and its docstrings are used).
    slave_doc : str
        Docstring of the slave module: its first paragraph says what the FMU
        is, the others its timing contract (the ports come from ``variables``).
    variables : list of (VariableSpec, str, float or int or None)
        Every FMI variable in value-reference order, with the unit written
        into ``modelDescription.xml`` (``""`` for none) and its start value.
    supported : str
        The CPython versions the FMU claims, e.g. ``"3.8+"``
        (``native_layer.supported_python()``).
    tested : sequence of str
        The CPython versions the tests run it with (``native_layer.TESTED_PYTHONS``).
    python_variable : str
        The environment variable that names a CPython (``native_layer.PYTHON_VARIABLE``).
    pythonfmu_version : str
        e.g. ``"0.7.0"``.
    inner_suffix : str
        File-name suffix of pythonfmu's binary behind the layer
        (``native_layer.INNER_SUFFIX``).
    platform : str
        FMI platform folder of the layer.
    start_values : tuple of (str, str, int), optional
        The parameter set baked in as start values: its file name, its
        SHA-256 and how many values it sets; None when the FMU's start values
        are the core's defaults.

    Returns
    -------
    str
        The HTML page.
    """
    core = slave_class.core_class
    core_module = sys.modules[core.__module__]
    paragraphs = _paragraphs(slave_doc)
    core_summary = " ".join(_paragraphs(core_module.__doc__)[:1] + _paragraphs(core.__doc__)[:1])
    experiment = slave_class.default_experiment
    v = html.escape(supported)
    lines = [
        "<!DOCTYPE html>",
        '<html lang="en">',
        "<head>",
        '<meta charset="utf-8">',
        f"<title>{html.escape(model_name)}: servo-cosim FMU</title>",
        f"<style>{_STYLE}</style>",
        "</head>",
        "<body>",
        f"<h1>{html.escape(model_name)}</h1>",
        f'<p class="lead">{_inline(slave_class.description)}</p>',
        "<h2>What it is</h2>",
        *(f"<p>{_inline(text)}</p>" for text in paragraphs[:1] + _paragraphs(slave_class.__doc__)),
        f"<p>Core (plain Python in <code>resources/</code>): <code>{html.escape(core.__module__)}."
        f"{html.escape(core.__qualname__)}</code>. {_inline(core_summary)}</p>",
        "<p>An FMI 2.0 co-simulation FMU built by servo-cosim's <code>build_fmus.py</code>.</p>",
        "<h2>Ports and timing</h2>",
        *_ports_table(variables),
        *(f"<p>{_inline(text)}</p>" for text in paragraphs[1:]),
        "<p>No output depends directly on an input (<code>modelDescription.xml</code> declares empty "
        "<code>dependencies</code>): a new input value changes the outputs only at the next "
        "<code>fmi2DoStep</code>, so connecting the FMUs in a loop makes no algebraic loop.</p>",
        "<h2>Errors and saved states</h2>",
        "<p>A mistake of the host is answered with <code>fmi2Error</code> and a logged message (status "
        "Error, sent even with logging off) that names the variable, its value and the allowed range, "
        "never with <code>fmi2Fatal</code>: invalid parameters at "
        "<code>fmi2ExitInitializationMode</code>; at <code>fmi2DoStep</code> a non-finite input, a "
        f"communication step outside (0, {_value(core.MAX_COMMUNICATION_STEP)}] s, or numbers "
        "that overflow. A refused <code>fmi2DoStep</code> leaves the instance exactly as it was. After "
        "an error the instance refuses further changes until <code>fmi2Reset</code> or "
        "<code>fmi2SetFMUstate</code>; reads, <code>fmi2Terminate</code> and "
        "<code>fmi2FreeInstance</code> still work.</p>",
        "<p><code>canGetAndSetFMUstate</code> and <code>canSerializeFMUstate</code> are true: a saved "
        "state holds the parameters, the inputs and the core's internal integrator and observer state, "
        "so restoring it reproduces the continuation exactly, also in another instance or process "
        "(the serialized form is JSON).</p>",
        "<h2>Default experiment</h2>",
        '<table id="default-experiment">',
        "<thead><tr><th>start time [s]</th><th>stop time [s]</th><th>step size [s]</th></tr></thead>",
        f"<tbody><tr><td>{_value(experiment.start_time)}</td><td>{_value(experiment.stop_time)}</td>"
        f'<td id="step-size">{_value(experiment.step_size)}</td></tr></tbody>',
        "</table>",
        "<h2>Runtime needs</h2>",
        '<table id="runtime">',
        f'<tr><th>Platform</th><td><span id="platform">{html.escape(platform)}</span> only: '
        f"<code>binaries/{html.escape(platform)}/{html.escape(model_name)}.so</code> is servo-cosim's "
        f"native FMI layer, which forwards every call to pythonfmu's binary "
        f"<code>{html.escape(model_name + inner_suffix)}</code>. There is no Windows or macOS binary: "
        "pythonfmu's own Windows DLL would bypass the layer (its error statuses and Python lookup) and "
        "is not tested, so it is left out.</td></tr>",
        f'<tr><th>Python</th><td>CPython <span id="python-versions">{v}</span> (also recorded in '
        f"<code>resources/python_version.txt</code>); tested with CPython "
        f'<span id="python-tested">{html.escape(", ".join(tested))}</span> in a plain C host, and in fmpy '
        "under the build interpreter and one other minor version. "
        "In a host process that already runs Python (fmpy, libcosimpy) the layer loads nothing and the "
        "FMU runs in the host's interpreter.</td></tr>",
        "<tr><th>Shared library</th><td>In a host process without Python (a C or C++ tool) the layer "
        "loads the first CPython that works, in this order: <ol>"
        f"<li>the one named by the environment variable <code>{html.escape(python_variable)}</code>: an "
        "interpreter (<code>/usr/bin/python3.12</code>) or its shared library "
        "(<code>libpython3.12.so.1.0</code>); when it is set nothing else is tried;</li>"
        "<li>the newest <code>libpython3.N.so.1.0</code>, then <code>libpython3.so</code>, on the library "
        "search path (<code>LD_LIBRARY_PATH</code>, the <code>ldconfig</code> cache);</li>"
        "<li>the <code>python3</code> on the <code>PATH</code>, asked for its shared library.</li></ol>"
        "The standard library that goes with it is found from the interpreter, or above the library's "
        "folder (<code>lib/python3.N/os.py</code>), and named as Python's home unless "
        "<code>PYTHONHOME</code> is set. "
        "When none works, <code>fmi2Instantiate</code> returns NULL and logs, with status fmi2Error, what "
        "was searched and how to install a CPython with its shared library (Debian/Ubuntu: "
        "<code>apt-get install libpython3.11</code>).</td></tr>",
        "<tr><th>Packages</th><td>None to install: the Python code in <code>resources/</code> uses the "
        "standard library only, and pythonfmu's Python runtime is bundled in "
        "<code>resources/pythonfmu/</code>.</td></tr>",
        f'<tr><th>Built with</th><td>pythonfmu <span id="pythonfmu-version">'
        f"{html.escape(pythonfmu_version)}</span></td></tr>",
        "</table>",
        "<h2>Start values</h2>",
        *_start_values_paragraph(start_values),
        *_variables_table(variables),
        "</body>", "</html>", "",
    ]
    return "\n".join(lines)


def _variables_table(variables):
    """Every variable with its unit, start value and range, as an HTML section."""
    lines = [
        "<h2>Variables</h2>",
        "<p>min and max are the range the FMU checks at <code>fmi2ExitInitializationMode</code>, also "
        "written into <code>modelDescription.xml</code>. FMI's <code>min</code> is inclusive: a lower "
        "bound marked (excluded) is itself refused (the value must be greater). An Integer parameter "
        "with a few choices (a friction law, a mode, a profile, a velocity source) names every choice "
        "in its description.</p>",
        '<table id="variables">',
        "<thead><tr><th>name</th><th>causality</th><th>type</th><th>unit</th><th>start</th>"
        "<th>min</th><th>max</th><th>description</th></tr></thead>",
        "<tbody>",
    ]
    for spec, unit, start in variables:
        low = _value(spec.minimum) + (" (excluded)" if spec.minimum_excluded else "")
        cells = (spec.name, spec.causality, spec.type_name, unit, _value(start), low, _value(spec.maximum),
                 spec.description)
        lines.append("<tr>" + "".join(f"<td>{html.escape(cell)}</td>" for cell in cells) + "</tr>")
    return lines + ["</tbody>", "</table>"]


def render_native_page(model_name, slave_class, variables, platforms, start_values=None):
    """The documentation page of one native FMU (the C core, no Python).

    Parameters
    ----------
    model_name, slave_class, variables, start_values
        As for :func:`render_page`: the pythonfmu FMU's slave class (its description and
        default experiment) and variables, which the native FMU has too.
    platforms : sequence of str
        The FMI platforms of its binaries, e.g. ``["linux64", "win64"]``.

    Returns
    -------
    str
        The HTML page.
    """
    experiment = slave_class.default_experiment
    binaries = ", ".join(f"<code>binaries/{html.escape(p)}/{html.escape(model_name)}."
                         f"{'dll' if p.startswith('win') else 'so'}</code>" for p in platforms)
    lines = [
        "<!DOCTYPE html>",
        '<html lang="en">',
        "<head>",
        '<meta charset="utf-8">',
        f"<title>{html.escape(model_name)}: servo-cosim native FMU</title>",
        f"<style>{_STYLE}</style>",
        "</head>",
        "<body>",
        f"<h1>{html.escape(model_name)} (native)</h1>",
        f'<p class="lead">{_inline(slave_class.description)}</p>',
        "<h2>What it is</h2>",
        "<p>The native build of servo-cosim's FMU of the same name: an FMI 2.0 co-simulation FMU whose "
        "core is C code that computes what the Python core computes, operation by operation, "
        '<strong id="no-python">with no Python</strong>: the binary needs only the C runtime of its '
        "platform (<code>needsExecutionTool=\"false\"</code>). It has the same variables, value "
        "references, units, ranges and start values as the Python-based FMU, so a scenario or a tool "
        "connects either one the same way.</p>",
        f'<p>Binaries: <span id="platforms">{binaries}</span>, compiled with '
        "<code>-O2 -ffp-contract=off -fno-fast-math</code>; the C files are in <code>sources/</code>.</p>",
        "<h2>Ports and timing</h2>",
        *_ports_table(variables),
        "<p>No output depends directly on an input: a new input value changes the outputs only at the "
        "next <code>fmi2DoStep</code>.</p>",
        "<h2>Errors and saved states</h2>",
        "<p>A mistake of the host is answered with <code>fmi2Error</code> and a logged message (sent even "
        "with logging off): a call out of the FMI 2.0 order, a wrong value reference, a parameter set "
        "after <code>fmi2ExitInitializationMode</code>, invalid parameters, a refused step (the instance "
        "is then left as it was). After an error the instance refuses further changes until "
        "<code>fmi2Reset</code> or <code>fmi2SetFMUstate</code>.</p>",
        "<p><code>canGetAndSetFMUstate</code> and <code>canSerializeFMUstate</code> are true. The "
        "serialized form is a checked binary layout (a header with a version, the model and the sizes, "
        "a checksum), read back by the native FMU of the same build and platform byte order only.</p>",
        "<h2>Default experiment</h2>",
        '<table id="default-experiment">',
        "<thead><tr><th>start time [s]</th><th>stop time [s]</th><th>step size [s]</th></tr></thead>",
        f"<tbody><tr><td>{_value(experiment.start_time)}</td><td>{_value(experiment.stop_time)}</td>"
        f'<td id="step-size">{_value(experiment.step_size)}</td></tr></tbody>',
        "</table>",
        "<h2>Start values</h2>",
        *_start_values_paragraph(start_values),
        *_variables_table(variables),
        "</body>", "</html>", "",
    ]
    return "\n".join(lines)
