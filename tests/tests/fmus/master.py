"""A small co-simulation master over FMPy's FMI 3.0 / 2.0 bindings (fmpy.fmi3, fmpy.fmi2),
written for emslev's tests: it steps FMUs that emslev exported together, tick by tick, and
prints the requested variables at every communication point as CSV.

Connections are by name: an input of one FMU reads the output of another FMU that has the same
name (emslev names both after the channel, `TOPIC.FIELD`). At each communication point the
outputs are read in dependency order (the model descriptions' output dependencies): an output
once every input it depends on has been set from its producer; then every input left is set,
and every FMU steps. This is the order emslev's tick engine runs its blocks in.

usage: master.py STEP STOP VAR,VAR,... FMU [FMU ...]
"""

import shutil
import sys
import time as clock

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave


def load(path):
    md = read_model_description(path)
    d = extract(path)
    cls = FMU3Slave if md.fmiVersion.startswith("3") else FMU2Slave
    fmu = cls(
        guid=md.guid,
        unzipDirectory=d,
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName=md.coSimulation.modelIdentifier,
    )
    return md, fmu, d


def main():
    step = float(sys.argv[1])
    stop = float(sys.argv[2])
    wanted = sys.argv[3].split(",")
    units = []
    for path in sys.argv[4:]:
        md, fmu, unpacked = load(path)
        v3 = md.fmiVersion.startswith("3")
        fmu.instantiate()
        if v3:
            fmu.enterInitializationMode(startTime=0.0, stopTime=stop)
        else:
            fmu.setupExperiment(startTime=0.0, stopTime=stop)
            fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        vr = {v.name: v.valueReference for v in md.modelVariables}
        inputs = [v.name for v in md.modelVariables if v.causality == "input"]
        outputs = []
        for o in md.outputs:
            deps = [d.name for d in (o.dependencies or [])]
            outputs.append((o.variable.name, deps))
        get = fmu.getFloat64 if v3 else fmu.getReal
        put = fmu.setFloat64 if v3 else fmu.setReal
        units.append(dict(fmu=fmu, dir=unpacked, v3=v3, vr=vr, inputs=inputs, outputs=outputs, get=get, put=put))
    producer = {}
    for u in units:
        for name, _ in u["outputs"]:
            producer[name] = u
    where = {}
    for w in wanted:
        for u in units:
            if w in u["vr"]:
                where[w] = u
                break
        else:
            sys.exit(f"no FMU has a variable {w}")
    print("t_s," + ",".join(wanted))
    n = int(round(stop / step))
    t0 = clock.perf_counter()
    for k in range(n + 1):
        t = k * step
        values = {}
        done = set()
        for u in units:
            u["set"] = set()

        def set_input(u, name):
            if name in u["set"]:
                return True
            if name in producer and producer[name] is not u:
                if name not in values:
                    return False
                u["put"]([u["vr"][name]], [values[name]])
            u["set"].add(name)
            return True

        todo = [(u, name, deps) for u in units for name, deps in u["outputs"]]
        while todo:
            left = []
            for u, name, deps in todo:
                if all(set_input(u, d) for d in deps):
                    values[name] = u["get"]([u["vr"][name]])[0]
                else:
                    left.append((u, name, deps))
            if len(left) == len(todo):
                sys.exit("the outputs' dependencies form a loop")
            todo = left
        row = [repr(t)]
        for w in wanted:
            u = where[w]
            row.append(repr(values[w] if w in values else u["get"]([u["vr"][w]])[0]))
        print(",".join(row))
        if k == n:
            break
        for u in units:
            for name in u["inputs"]:
                set_input(u, name)
        ended = False
        for u in units:
            if u["v3"]:
                r = u["fmu"].doStep(currentCommunicationPoint=t, communicationStepSize=step)
                ended |= bool(r[1])
            else:
                u["fmu"].doStep(currentCommunicationPoint=t, communicationStepSize=step)
        if ended:
            break
    sys.stderr.write(f"stepped {k + 1} points in {clock.perf_counter() - t0:.3f} s\n")
    for u in units:
        u["fmu"].terminate()
        u["fmu"].freeInstance()
        u["fmu"].freeLibrary()
        shutil.rmtree(u["dir"], ignore_errors=True)


if __name__ == "__main__":
    main()
