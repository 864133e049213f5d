"""Writes docs/ROBOTS.md from the catalog: .venv/bin/python docs/make_robots_md.py > docs/ROBOTS.md"""

from payloadid.robots import get_robot, robot_names

print("# Robot catalog\n")
print("Written by `.venv/bin/python docs/make_robots_md.py > docs/ROBOTS.md` from `payloadid.robots`.\n")
for n in robot_names():
    s = get_robot(n)
    print(f"## `{n}`: {s.title}\n")
    print(f"- approximate: {'yes' if s.approximate else 'no'}; rated payload {s.rated_payload:g} kg; "
          f"log rate {s.sample_rate:g} Hz")
    print(f"- sources: {s.sources}")
    if s.notes:
        print(f"- notes: {s.notes}")
    print("\n| joint | range (rad) | vel (rad/s) | acc (rad/s^2) | rated torque (N.m) | gear | Kt (N.m/A) | eff | N.m/A at joint | armature (kg m^2) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for j in s.joints:
        print(f"| {j.name} | [{j.lower:.3f}, {j.upper:.3f}] | {j.velocity:.3f} | {j.acceleration:g} | {j.effort:g} | "
              f"{j.gear_ratio:g} | {j.torque_constant:g} | {j.efficiency:g} | {j.torque_per_amp:.2f} | {j.armature:g} |")
    print("\n| link | mass (kg) | COM (m, body frame) |")
    print("|---|---|---|")
    for l in s.links:
        print(f"| {l.name} | {l.mass:g} | ({', '.join(f'{c:.4f}' for c in l.com)}) |")
    print()
