"""Write the subdivided walls of scenes/cornell_glossy.xml (run from the repo root):

    python scenes/tools/make_cornell_glossy.py

Each wall of Mitsuba's mi.cornell_box() becomes a 10 x 10 grid of quads (200
triangles; 1,026 triangles in the scene with the boxes and the light), as
the paper's glossy Cornell box has about 1K triangles.
"""

import pathlib

import numpy as np

# to_world matrices of the walls of mi.cornell_box() (Mitsuba 3.9)
WALLS = {
    'floor':   [[1, 0, 0, 0], [0, 0, 1, -1], [0, -1, 0, 0], [0, 0, 0, 1]],
    'ceiling': [[1, 0, 0, 0], [0, 0, -1, 1], [0, 1, 0, 0], [0, 0, 0, 1]],
    'back':    [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, -1], [0, 0, 0, 1]],
    'green':   [[0, 0, -1, 1], [0, 1, 0, 0], [1, 0, 0, 0], [0, 0, 0, 1]],
    'red':     [[0, 0, 1, -1], [0, 1, 0, 0], [-1, 0, 0, 0], [0, 0, 0, 1]],
}
N = 10


def wall_obj(matrix) -> str:
    m = np.array(matrix, dtype=np.float64)
    u = np.linspace(-1, 1, N + 1)
    xs, ys = np.meshgrid(u, u, indexing='xy')
    local = np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size), np.ones(xs.size)])
    world = (m @ local)[:3].T
    normal = m[:3, :3] @ np.array([0, 0, 1.0])
    lines = [f'v {x:.6f} {y:.6f} {z:.6f}' for x, y, z in world]
    lines.append('vn {:.6f} {:.6f} {:.6f}'.format(*normal))
    for j in range(N):
        for i in range(N):
            a = j * (N + 1) + i + 1
            b, c, d = a + 1, a + N + 2, a + N + 1
            lines.append(f'f {a}//1 {b}//1 {c}//1')
            lines.append(f'f {a}//1 {c}//1 {d}//1')
    return '\n'.join(lines) + '\n'


if __name__ == '__main__':
    out = pathlib.Path(__file__).resolve().parents[1] / 'meshes'
    for name, matrix in WALLS.items():
        (out / f'cornell_{name}.obj').write_text(wall_obj(matrix))
        print(out / f'cornell_{name}.obj')
